"""``tune``: search the cueing profile for the best perceived-motion score on a recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from p3dof.cli._common import EXIT_OK, add_rig_arg, positive, ranged, rig_from_args, say
from p3dof.cli.runtime import add_recording_arg, open_recording_source
from p3dof.exceptions import OutputError

__all__ = ["add_parsers", "cmd_tune"]


def cmd_tune(args: argparse.Namespace) -> int:
    """Search the cueing profile for the best perceived-motion score on a recording."""
    from p3dof.cli._common import parallel_kwargs
    from p3dof.cueing import load_profile, save_profile
    from p3dof.studies.tuning import tune

    src = open_recording_source(args.recording)
    samples = list(src.samples)
    if args.duration:
        samples = [s for s in samples if s.t - samples[0].t <= args.duration]
    rig = rig_from_args(args)
    start = load_profile(args.profile if args.profile else rig.profile_for(src.url))
    if args.algorithm == "mpc" and not args.profile and start.algorithm != "mpc":
        start = load_profile("mpc")  # the rig's profile is classical: start from the bundled MPC one
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise OutputError(f"{out}: is a directory; --out takes the profile file to write")
    existed = out.exists()
    try:  # can it be written? (checked before the search, which takes minutes)
        with open(out, "a"):
            pass
    except OSError as e:
        raise OutputError(f"cannot write {out}: {e.strerror or e}") from None
    if not existed:
        out.unlink()
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.evaluations, desc="tune", unit="run", file=sys.stderr)

    def progress(n: int, cost: float, best: float) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"best score {-best:+.3f}")
        elif n == 1 or n % 5 == 0 or n == args.evaluations:
            say(f"tune: run {n}/{args.evaluations}, best cost {best:+.3f}")

    try:
        res = tune(
            samples,
            start,
            rig,
            evaluations=args.evaluations,
            seed=args.seed,
            margin=args.margin,
            progress=progress,
            algorithm=args.algorithm,
            **parallel_kwargs(args),
        )
    finally:
        if bar is not None:
            bar.close()
    path = save_profile(out, res.profile)
    head = [
        f"# tuned by `p3dof tune {args.recording} --algorithm {args.algorithm}` ({res.evaluations} runs, seed"
        f" {args.seed}, margin {args.margin:g}):",
        f"# perceived-motion score {res.before.score:+.3f} -> {res.after.score:+.3f} (p3dof.cueing.perception; higher is better)",
    ]
    head += [f"#   {k}: {a:.4g} -> {b:.4g}" for k, (a, b) in res.values.items()]
    text = path.read_text()
    path.write_text("\n".join(head) + "\n" + text)
    load_profile(path)  # it must load as written
    print(f"p3dof tune: {args.recording}, {len(samples)} samples, {res.evaluations} runs")
    print("before:")
    for line in res.before.lines():
        print("  " + line)
    print("after:")
    for line in res.after.lines():
        print("  " + line)
    print("changed:")
    for k, (a, b) in res.values.items():
        print(f"  {k:<26} {a:8.4g} -> {b:8.4g}")
    print(f"wrote {path} (try: p3dof demo --profile {path})")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    p = sub.add_parser(
        "tune",
        help="search the cueing profile for the best perceived-motion score on a recording (writes a profile)",
    )
    add_recording_arg(p)
    p.add_argument("--out", required=True, metavar="PROFILE", help="the profile TOML to write")
    p.add_argument(
        "--algorithm",
        choices=["classical", "mpc"],
        default="classical",
        help="cueing to tune: the washout's gains, filters and tilt (classical, default) or the MPC's weights and"
        " bounds (mpc; starts from --profile if given, else the bundled MPC profile; ~5x slower per run)",
    )
    p.add_argument("--profile", metavar="FILE", help="start from this profile (default: the rig's, else bundled)")
    p.add_argument(
        "--evaluations", type=int, default=40, metavar="N", help="runs the search may make (default 40; each one pass)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the search (reproducible; default 0)")
    p.add_argument(
        "--margin",
        type=ranged(0.0, 0.5, ""),
        default=0.1,
        metavar="F",
        help="share of the motor range to keep unused (0.1)",
    )
    p.add_argument("--duration", type=positive, metavar="S", help="tune on the first S seconds only")
    from p3dof.cli._common import add_parallel_args

    add_parallel_args(p)
    add_rig_arg(p)
    p.set_defaults(func=cmd_tune)
