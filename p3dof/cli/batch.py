"""Several recordings for ``assess`` and ``size``: ``RECORDING...`` (paths or globs), ``--workers``
and ``--scheduler``. One recording runs the command as it always has; several run the batch
(:mod:`p3dof.studies.batch`): one row per recording and a summary, ``--out`` writes them as CSV and
JSON."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from p3dof.cli._common import EXIT_LIMITS, EXIT_NO_TELEMETRY, EXIT_OK, add_parallel_args, rig_from_args, say
from p3dof.exceptions import InvalidInputError

__all__ = ["add_recordings_arg", "cmd_batch", "one_or_many"]


def add_recordings_arg(p: argparse.ArgumentParser) -> None:
    """The ``RECORDING...`` positional (one or more) and the batch's ``--workers`` / ``--scheduler``."""
    p.add_argument(
        "recording",
        nargs="+",
        metavar="RECORDING",
        help="telemetry recordings (.csv, .csv.gz, .ibt; globs such as 'rec/*.csv.gz') or 'sample'; several: one"
        " row each and a summary (--out writes them as CSV and JSON; docs/scaling.md)",
    )
    add_parallel_args(p)


def one_or_many(
    single: Callable[[argparse.Namespace], int], kind: str, to_url: Callable[[str], str]
) -> Callable[[argparse.Namespace], int]:
    """The command function of ``assess`` / ``size`` (``kind``): ``single`` for one recording (its
    output as before), :func:`cmd_batch` for several (``to_url``: a RECORDING argument's source URL,
    :func:`p3dof.cli.runtime._recording_url`)."""
    from p3dof.studies.batch import expand_recordings

    def command(args: argparse.Namespace) -> int:
        recordings = expand_recordings(args.recording)
        if len(recordings) == 1:
            args.recording = recordings[0]
            return single(args)
        return cmd_batch(args, kind, [(t, to_url(t)) for t in recordings])

    command.__doc__ = single.__doc__
    return command


def _refuse_single_only(args: argparse.Namespace, kind: str) -> None:
    """Flags that make sense for one recording only."""
    flags = {"device": "--device", "view": "--view", "pose_out": "--pose-out", "write_fix": "--write-fix"}
    for dest, flag in flags.items():
        value = getattr(args, dest, None)
        if value is not None:
            raise InvalidInputError(flag, str(value), f"works with one recording; {kind} was given several")


def cmd_batch(args: argparse.Namespace, kind: str, recordings: list[tuple[str, str]]) -> int:
    """``assess`` / ``size`` over several recordings (``(as given, source URL)``): the table and the summary (``--json``: as
    JSON), ``--out DIR``: ``KIND-batch.csv``, ``KIND-summary.csv``, ``KIND-batch.json``. Exit 5 when no
    recording could be run; ``assess``: 3 when one left a limit (as a single run)."""
    from p3dof.cli._common import parallel_kwargs
    from p3dof.cueing import load_profile
    from p3dof.outputs import check_output_dir
    from p3dof.studies.batch import BatchSpec, run_batch

    out = check_output_dir(args.out) if args.out else None  # before the work
    _refuse_single_only(args, kind)
    par = parallel_kwargs(args)
    rig = rig_from_args(args)
    loaded: dict[str, Any] = {}
    jobs = []
    for text, url in recordings:
        chosen = args.profile if args.profile else rig.profile_for(url)
        key = repr(chosen)
        if key not in loaded:
            loaded[key] = load_profile(chosen)  # a bad profile fails now, not in every task
        jobs.append((text, url, loaded[key]))
    if kind == "assess":
        spec = BatchSpec(
            kind,
            rig,
            duration=args.duration,
            solver=args.solver,
            rate=args.rate,
            watchdog=args.watchdog,
            ramp=args.ramp,
        )
    else:
        spec = BatchSpec(
            kind,
            rig,
            duration=args.duration,
            payload_kg=args.payload_kg,
            com_height_m=args.com_height_m,
            max_step_rate=args.max_step_rate,
            step_rate_source="--max-step-rate (the controller's)" if args.max_step_rate is not None else None,
            fix_search=not args.no_fix_search,
        )
    where = (
        f"on the Dask cluster at {par['scheduler']}"
        if par["scheduler"]
        else f"{min(par['workers'], len(jobs))} process(es)"
    )
    if not args.json:
        say(f"{kind}: {len(jobs)} recordings on {rig.name}, {where}")
    bar = None
    if sys.stderr.isatty() and not args.json:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=kind, unit="recording", file=sys.stderr)
    shown = [0]

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)
        elif not args.json and (done == total or done - shown[0] >= max(1, total // 10)):
            shown[0] = done
            say(f"{kind}: {done}/{total} recordings")

    try:
        res = run_batch(spec, jobs, progress=progress, **par)
    finally:
        if bar is not None:
            bar.close()
    files = res.write(out) if out is not None else []
    if args.json:
        print(json.dumps({**res.as_dict(), "files": [str(f) for f in files]}, indent=2, default=float))
    else:
        print(f"p3dof {kind}: {len(res.rows)} recordings on {rig.name}")
        for line in res.lines():
            print(line)
        for f in files:
            print(f"wrote {f}")
    s = res.summary()
    if not res.ok:
        say(f"error: none of the {len(res.rows)} recordings could be run (no usable sample); nothing to {kind}")
        return EXIT_NO_TELEMETRY
    if s["failed"]:
        say(f"warning: {s['failed']} of {s['recordings']} recordings could not be run (their rows say why)")
    if kind == "assess" and s["limit_violations"] + s["rate_violations"]:
        return EXIT_LIMITS
    return EXIT_OK
