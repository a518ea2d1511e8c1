"""Many recordings at once: the batch ``p3dof assess`` / ``p3dof size`` (issue 27, part 4).

Each recording is one task of :func:`p3dof.parallel.run_map` (in this process, in worker processes
or on a Dask cluster): it runs offline through the cueing, the IK and the rig's stepper model, and
comes back as one row of plain numbers (SI, or the unit in the column's name). The rows are in the
recordings' order and hold nothing measured on the wall clock, so a parallel batch gives the serial
batch's rows, number for number. A recording that cannot be run (missing, unreadable, no usable
sample, too short) is a failed row with its error: it is counted, the batch goes on.

:class:`BatchResult` holds the rows and the summary (totals, the worst recording), prints them as a
table (:meth:`BatchResult.lines`) and writes them as CSV and JSON (:meth:`BatchResult.write`).

When it pays (see ``docs/scaling.md``): ``assess`` costs ~0.1 s of one core per second of
recording here (an hour of recordings: ~6 min), ``size`` with its fix search ~9x that; the start-up
of worker processes (~1-2 s each) is paid back from a few recordings on.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from p3dof.exceptions import InvalidInputError, OutputError, P3dofError, TelemetryError

__all__ = [
    "ASSESS_COLUMNS",
    "KINDS",
    "SIZE_COLUMNS",
    "BatchResult",
    "BatchSpec",
    "expand_recordings",
    "find_fix",
    "recording_motion",
    "run_batch",
]

KINDS = ("assess", "size")
"""What a batch does to each recording: ``assess`` (the cueing quality and the torque, as
``p3dof assess``) or ``size`` (the torque verdict and, when it is not OK, the fix, as ``p3dof size``)."""

_COMMON = ["recording", "status", "duration_s", "samples", "rejected"]
ASSESS_COLUMNS = [
    *_COMMON,
    "driven_s",
    "score",
    "partial",
    "soft_limit_s",
    "beyond_edge_s",
    "workspace_max",
    "tracking_rms_deg",
    "limit_violations",
    "rate_violations",
    "solver_failures",
    "torque_verdict",
    "torque_margin",
    "error",
]
"""The columns of an ``assess`` row: ``score`` is the perceived-motion score
(:class:`p3dof.cueing.perception.CueingQuality`, higher is better; empty when nothing was driven),
``workspace_max`` the largest share of the reach used in any DOF, ``torque_margin`` the smallest
share of the motor's curve left over the run (negative: overload)."""

SIZE_COLUMNS = [
    *_COMMON,
    "verdict",
    "margin",
    "margin_t_s",
    "margin_motor",
    "peak_Nm",
    "rms_Nm",
    "static_Nm",
    "peak_rpm",
    "peak_step_rate",
    "missed_s",
    "fix",
    "fix_verified",
    "error",
]
"""The columns of a ``size`` row (:class:`p3dof.sizing.report.TorqueReport`): the verdict, the
smallest margin over the three motors (when, which motor), the largest peak / RMS / static torque at
the motor shaft [N m], speed [rpm] and microstep rate [1/s], the time any motor misses steps [s],
and the fix found by re-running the motion (its one-line text; empty without a search)."""


class _NoUsableSample(P3dofError):
    """A recording of the batch has no usable telemetry sample (every one rejected, or none): its
    row's error."""


@dataclass(frozen=True)
class BatchSpec:
    """What is done to every recording of a batch (picklable: it travels to the workers).

    Attributes:
        kind: One of :data:`KINDS`.
        rig: The :class:`p3dof.model.rig.Rig` the recordings run on.
        duration: Only the first ``duration`` seconds of each recording [s] (None: all of it).
        solver: IK backend (``assess``; None: the rig's).
        rate: Control rate [Hz] (``assess``; ``size`` runs at the pipeline's default, as the
            command does).
        watchdog: Telemetry watchdog [s] (``assess``).
        ramp: Soft start [s] (``assess``).
        payload_kg, com_height_m: The payload on the plate [kg] and its centre of mass above the
            seat pan [m] (None: the rig's ``[payload]``).
        max_step_rate: Step pulses/s per motor the controller gives (``size``; None: the rig's).
        step_rate_source: Where ``max_step_rate`` comes from, for the report (None: the rig).
        fix_search: ``size``: search (and verify) the fix of a recording that is not OK.
    """

    kind: str
    rig: Any
    duration: float | None = None
    solver: str | None = None
    rate: float = 100.0
    watchdog: float = 0.5
    ramp: float = 2.0
    payload_kg: float | None = None
    com_height_m: float | None = None
    max_step_rate: float | None = None
    step_rate_source: str | None = None
    fix_search: bool = True

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidInputError("kind", self.kind, f"must be one of {', '.join(KINDS)}")


def expand_recordings(patterns: Sequence[str]) -> list[str]:
    """The recordings named by ``patterns``, in order: a pattern with ``*``, ``?`` or ``[`` is a glob
    (its matches sorted; one that matches nothing is kept as it is, so it fails as a missing file),
    anything else (a path, ``sample``, a ``file://`` / ``ibt://`` URL) is kept as it is."""
    import glob

    out: list[str] = []
    for p in patterns:
        if "://" not in p and glob.has_magic(p):
            found = sorted(glob.glob(str(Path(p).expanduser())))
            out += found or [p]
        else:
            out.append(p)
    return out


def recording_motion(url: str, profile: Any, duration: float | None = None) -> Callable[[Any], Any]:
    """``rig -> (t, crank angles, active)`` of the recording at ``url`` run on that rig's stepper
    model: the motion the fix search (:func:`p3dof.sizing.fixes.search_fix`) re-runs for each
    candidate rig."""
    from p3dof.runtime.session import Session

    def run(rig: Any) -> Any:
        rep = Session.from_rig(rig, url, profile=profile, solver="closed-form").run(duration, offline=True)
        return rep.t, rep.actual, rep.active

    return run


def find_fix(
    tr: Any,
    rig: Any,
    motion: Callable[[Any], Any],
    payload_kg: float | None,
    com_height_m: float | None,
    max_step_rate: float | None,
    progress: Callable[[str], None] | None = None,
) -> None:
    """Search the fix of a torque report that is not OK (:func:`p3dof.sizing.fixes.search_fix`)
    and put it into ``tr``: ``tr.fix``, and its text first in ``tr.fixes`` (the gearbox guesses of
    the report give way to it)."""
    from p3dof.sizing.fixes import search_fix

    fix = search_fix(rig, motion, payload_kg, com_height_m, max_step_rate, progress=progress)
    tr.fix = fix
    tr.fixes = [fix.text()] + [f for f in tr.fixes if "gearbox" not in f and not f.startswith("refused")]
    if fix.refused:
        tr.fixes.insert(1, "refused: " + "; ".join(fix.refused[:3]) + ("; ..." if len(fix.refused) > 3 else ""))


def _open(url: str) -> Any:
    from p3dof.telemetry import open_source

    try:
        return open_source(url)
    except TelemetryError as e:
        if e.reason == "empty_recording":
            raise _NoUsableSample("no usable telemetry sample (it has no data rows)") from None
        raise


def _ran(rep: Any) -> None:
    """A run stopped by a signal ends the batch (as Ctrl-C ends a serial one); a run that accepted
    no sample is a recording without a usable one."""
    s = rep.summary
    if s.interrupted:
        raise KeyboardInterrupt
    tel = s.telemetry
    if tel["accepted"] == 0:
        rej = ", ".join(f"{k} {v}" for k, v in sorted(tel["rejected"].items(), key=lambda kv: -kv[1]))
        why = f"{rej} rejected" if rej else "it has no data rows"
        raise _NoUsableSample(f"no usable telemetry sample ({why})")


def _common(name: str, rep: Any) -> dict[str, Any]:
    s = rep.summary
    return {
        "recording": name,
        "status": "ok",
        "duration_s": float(rep.t[-1] - rep.t[0]) if len(rep.t) else 0.0,
        "samples": int(s.telemetry["accepted"]),
        "rejected": int(s.samples_rejected),
        "error": "",
    }


def _assess(name: str, url: str, profile: Any, spec: BatchSpec) -> dict[str, Any]:
    """One recording as ``p3dof assess`` runs it (simulated motors, offline)."""
    from p3dof.cueing.perception import assess_report
    from p3dof.model.kinematics import Platform
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.sizing.torque import assess_run

    rig = spec.rig
    pipe = Pipeline(
        _open(url),
        SimulatedMotors.for_rig(rig),
        solver=spec.solver or rig.solver,
        profile=profile,
        platform=Platform(rig.geometry),
        limits=rig.limits,
        rate=spec.rate,
        watchdog_timeout=spec.watchdog,
        park=rig.park,
        ramp_time=spec.ramp,
    )
    rep = pipe.run_offline(duration=spec.duration, progress=False)
    _ran(rep)
    s = rep.summary
    row = _common(name, rep)
    dt = 1.0 / s.rate_hz if s.rate_hz else 0.0
    row.update(
        driven_s=float(s.driven_s),
        score=None,
        partial="",
        soft_limit_s=s.soft_limit_ticks * dt,
        beyond_edge_s=s.beyond_edge_ticks * dt,
        workspace_max=None,
        tracking_rms_deg=None if s.tracking_rms_deg is None else float(s.tracking_rms_deg),
        limit_violations=int(s.limit_violations),
        rate_violations=int(s.rate_violations),
        solver_failures=int(s.solver_failures),
        torque_verdict="",
        torque_margin=None,
    )
    if rep.active.any() and len(rep.t) >= 3:  # as the command: a report only of a driven run
        q = assess_report(rep, pipe.platform)
        tr = assess_run(rep, rig, spec.payload_kg, spec.com_height_m)
        row.update(
            score=float(q.score),
            partial=q.partial or "",
            workspace_max=max(float(v["max"]) for v in q.workspace.values()),
            torque_verdict=tr.verdict,
            torque_margin=min(float(m.margin) for m in tr.motors),
        )
    return row


def _size(name: str, url: str, profile: Any, spec: BatchSpec) -> dict[str, Any]:
    """One recording as ``p3dof size`` runs it: the torque verdict and, if not OK, the fix."""
    from p3dof.model.kinematics import Platform
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.sizing.torque import assess_run

    rig = spec.rig
    pipe = Pipeline(
        _open(url),
        SimulatedMotors.for_rig(rig),
        profile=profile,
        platform=Platform(rig.geometry),
        limits=rig.limits,
        park=rig.park,
    )
    rep = pipe.run_offline(duration=spec.duration, progress=False)
    _ran(rep)
    if len(rep.t) < 3:
        raise InvalidInputError(
            "duration", spec.duration, f"{len(rep.t)} control tick(s) are too short to judge the torque"
        )
    tr = assess_run(rep, rig, spec.payload_kg, spec.com_height_m, spec.max_step_rate, spec.step_rate_source)
    if tr.verdict != "OK" and spec.fix_search:
        find_fix(
            tr,
            rig,
            recording_motion(url, profile, spec.duration),
            spec.payload_kg,
            spec.com_height_m,
            spec.max_step_rate,
        )
    worst = min(range(len(tr.motors)), key=lambda i: tr.motors[i].margin)
    m = tr.motors[worst]
    row = _common(name, rep)
    row.update(
        verdict=tr.verdict,
        margin=float(m.margin),
        margin_t_s=float(m.margin_t),
        margin_motor=worst + 1,
        peak_Nm=max(float(v.peak_Nm) for v in tr.motors),
        rms_Nm=max(float(v.rms_Nm) for v in tr.motors),
        static_Nm=max(float(v.static_Nm) for v in tr.motors),
        peak_rpm=max(float(v.peak_rpm) for v in tr.motors),
        peak_step_rate=max(float(v.peak_step_rate) for v in tr.motors),
        missed_s=max(float(v.missed_s) for v in tr.motors),
        fix=tr.fixes[0] if tr.fix is not None else "",
        fix_verified=None if tr.fix is None else bool(tr.fix.verified),
    )
    return row


def _task(job: tuple[str, str, Any, BatchSpec]) -> dict[str, Any]:
    """One recording -> its row; an error of the recording (p3dof's, a file's, a value's) is the
    row's ``error``, not the batch's."""
    name, url, profile, spec = job
    try:
        return (_assess if spec.kind == "assess" else _size)(name, url, profile, spec)
    except (P3dofError, OSError, ValueError) as e:
        cols = ASSESS_COLUMNS if spec.kind == "assess" else SIZE_COLUMNS
        row: dict[str, Any] = dict.fromkeys(cols)
        row.update(recording=name, status="failed", error=str(e) or type(e).__name__)
        return row


def run_batch(
    spec: BatchSpec,
    recordings: Sequence[tuple[str, str, Any]],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BatchResult:
    """Assess or size every recording (``(name, source URL, cueing profile)``: the name is what the
    rows call it) as ``spec`` says, on ``workers`` processes or the Dask cluster at ``scheduler``
    (:func:`p3dof.parallel.run_map`); ``progress(done, total)`` as recordings finish.

    Raises:
        InvalidInputError: ``workers`` < 1 or a malformed ``scheduler``.
        ClusterError: The scheduler cannot be reached (:mod:`p3dof.parallel`).
    """
    from p3dof.parallel import run_map

    jobs = [(name, url, profile, spec) for name, url, profile in recordings]
    rows = run_map(_task, jobs, workers=workers, scheduler=scheduler, progress=progress)
    return BatchResult(spec.kind, rows)


def _num(v: Any, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else str(format(v, spec))


@dataclass
class BatchResult:
    """The rows of a batch (one per recording, in order; :data:`ASSESS_COLUMNS` or
    :data:`SIZE_COLUMNS`) and their summary.

    Attributes:
        kind: One of :data:`KINDS`.
        rows: One dict per recording; ``status`` ``"ok"`` or ``"failed"`` (then ``error`` says why
            and the figures are None).
    """

    kind: str
    rows: list[dict[str, Any]] = field(default_factory=list)

    @property
    def columns(self) -> list[str]:
        return ASSESS_COLUMNS if self.kind == "assess" else SIZE_COLUMNS

    @property
    def ok(self) -> list[dict[str, Any]]:
        """The rows of the recordings that ran."""
        return [r for r in self.rows if r["status"] == "ok"]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of the recordings that could not be run."""
        return [r for r in self.rows if r["status"] != "ok"]

    def summary(self) -> dict[str, Any]:
        """Totals over the batch and its worst recording: ``recordings``, ``ok``, ``failed``,
        ``hours`` (of recordings that ran), ``samples``, ``rejected``; ``assess``: ``mean_score``,
        ``worst`` (the lowest score: ``recording``, ``score``), ``worst_torque`` (the smallest
        torque margin: ``recording``, ``verdict``, ``margin``), ``limit_violations``,
        ``rate_violations``; ``size``: ``verdicts`` (count of each), ``worst`` (the smallest margin:
        ``recording``, ``verdict``, ``margin``, ``fix``)."""
        ok = self.ok
        out: dict[str, Any] = {
            "recordings": len(self.rows),
            "ok": len(ok),
            "failed": len(self.rows) - len(ok),
            "hours": sum(r["duration_s"] for r in ok) / 3600.0,
            "samples": sum(r["samples"] for r in ok),
            "rejected": sum(r["rejected"] for r in ok),
        }
        if self.kind == "assess":
            scored = [r for r in ok if r["score"] is not None]
            out["mean_score"] = sum(r["score"] for r in scored) / len(scored) if scored else None
            w = min(scored, key=lambda r: r["score"]) if scored else None
            out["worst"] = None if w is None else {"recording": w["recording"], "score": w["score"]}
            judged = [r for r in ok if r["torque_margin"] is not None]
            t = min(judged, key=lambda r: r["torque_margin"]) if judged else None
            out["worst_torque"] = (
                None
                if t is None
                else {"recording": t["recording"], "verdict": t["torque_verdict"], "margin": t["torque_margin"]}
            )
            out["limit_violations"] = sum(r["limit_violations"] for r in ok)
            out["rate_violations"] = sum(r["rate_violations"] for r in ok)
        else:
            verdicts: dict[str, int] = {}
            for r in ok:
                verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
            out["verdicts"] = verdicts
            w = min(ok, key=lambda r: r["margin"]) if ok else None
            out["worst"] = (
                None
                if w is None
                else {"recording": w["recording"], "verdict": w["verdict"], "margin": w["margin"], "fix": w["fix"]}
            )
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "recordings": self.rows, "summary": self.summary()}

    def lines(self) -> list[str]:
        """The table (one line per recording) and the summary, as text (s, N m, rpm, %)."""
        width = min(48, max([len("recording"), *(len(r["recording"]) for r in self.rows)]))

        def name(r: dict[str, Any]) -> str:
            n = str(r["recording"])
            return (n if len(n) <= width else "..." + n[-(width - 3) :]).ljust(width)

        out: list[str] = []
        if self.kind == "assess":
            out.append(
                f"  {'recording'.ljust(width)}  duration  samples  score   soft-limit  torque (margin)          violations"
            )
            for r in self.rows:
                if r["status"] != "ok":
                    out.append(f"  {name(r)}  FAILED: {r['error']}")
                    continue
                m = r["torque_margin"]
                torque = f"{r['torque_verdict'] or '-'} ({_num(None if m is None else m * 100, '+.0f')} %)"
                out.append(
                    f"  {name(r)}  {r['duration_s']:7.1f}s  {r['samples']:7d}  {_num(r['score'], '+.3f'):>6}"
                    f"  {r['soft_limit_s']:8.1f}s  {torque:<24}  {r['limit_violations'] + r['rate_violations']}"
                )
        else:
            out.append(
                f"  {'recording'.ljust(width)}  duration  verdict              margin (when, motor)     peak N m"
                "  peak rpm  missed s  fix"
            )
            for r in self.rows:
                if r["status"] != "ok":
                    out.append(f"  {name(r)}  FAILED: {r['error']}")
                    continue
                when = f"{r['margin'] * 100:+5.0f} % (t={r['margin_t_s']:.2f} s, {r['margin_motor']})"
                fix = r["fix"] or "-"
                out.append(
                    f"  {name(r)}  {r['duration_s']:7.1f}s  {r['verdict']:<19}  {when:<23}  {r['peak_Nm']:8.2f}"
                    f"  {r['peak_rpm']:8.0f}  {r['missed_s']:8.2f}  {fix}"
                )
        s = self.summary()
        out.append(
            f"  {s['recordings']} recordings: {s['ok']} ran ({s['hours'] * 60:.1f} min, {s['samples']} samples"
            f" accepted, {s['rejected']} rejected), {s['failed']} failed"
        )
        w = s["worst"]
        if self.kind == "assess":
            if w is not None:
                out.append(f"  worst cueing: {w['recording']} (score {w['score']:+.3f}; mean {s['mean_score']:+.3f})")
            t = s["worst_torque"]
            if t is not None:
                out.append(f"  worst torque: {t['recording']} ({t['verdict']}, margin {t['margin'] * 100:+.0f} %)")
            out.append(f"  limit violations: {s['limit_violations']}   rate violations: {s['rate_violations']}")
        else:
            if s["verdicts"]:
                out.append("  verdicts: " + ", ".join(f"{k} {v}" for k, v in s["verdicts"].items()))
            if w is not None:
                out.append(f"  worst: {w['recording']} ({w['verdict']}, margin {w['margin'] * 100:+.0f} %)")
                if w["fix"]:
                    out.append(f"  its fix: {w['fix']}")
        return out

    def write(self, folder: str | Path) -> list[Path]:
        """``KIND-batch.csv`` (the rows), ``KIND-summary.csv`` (figure, value) and ``KIND-batch.json``
        (both) in ``folder``; the paths written.

        Raises:
            OutputError: A file cannot be written.
        """
        import csv

        from p3dof.outputs import fmt

        folder = Path(folder)
        rows_csv = folder / f"{self.kind}-batch.csv"
        summary_csv = folder / f"{self.kind}-summary.csv"
        path_json = folder / f"{self.kind}-batch.json"

        def cell(v: Any) -> str:
            return "" if v is None else fmt(v)

        try:
            with open(rows_csv, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(self.columns)
                for r in self.rows:
                    w.writerow([cell(r[c]) for c in self.columns])
            with open(summary_csv, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["figure", "value"])
                for k, v in self.summary().items():
                    if isinstance(v, dict):
                        for kk, vv in v.items():
                            w.writerow([f"{k}.{kk}", cell(vv)])
                    else:
                        w.writerow([k, cell(v)])
            path_json.write_text(json.dumps(self.as_dict(), indent=2, default=float) + "\n")
        except OSError as e:
            raise OutputError(f"cannot write in {folder}: {e.strerror or e}") from None
        return [rows_csv, summary_csv, path_json]
