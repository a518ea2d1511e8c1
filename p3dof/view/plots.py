"""Plots of a run (matplotlib, Agg backend: no display needed). Degrees and millimetres, labelled.

Legends sit outside the data (above each panel), so they hide nothing; the three motors differ by
colour *and* line style, so coinciding curves (motors 2 and 3 in pure pitch) stay distinguishable.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from p3dof.runtime.report import RunReport

__all__ = ["plot_cueing", "plot_desired_vs_actual", "plot_motor_angles", "write_outputs"]

COLORS = ("tab:blue", "tab:orange", "tab:green")
STYLES = ("-", "--", ":")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _source_note(report: RunReport) -> str:
    src = report.summary.source
    return "bundled synthetic session" if src == "sample" else src


def _legend_above(ax: Any, ncol: int) -> None:
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=ncol, fontsize=8, frameon=False, borderaxespad=0.2)


def plot_motor_angles(report: RunReport, path: str | Path, limit_rad: float) -> Path:
    """The paper's Fig. 7: calculated (desired) motor angles over the session."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    for n in range(3):
        ax.plot(
            report.t,
            np.degrees(report.desired[:, n]),
            color=COLORS[n],
            ls=STYLES[n],
            lw=1.4 if n == 0 else 1.1,
            label=f"motor {n + 1}",
        )
    lim = float(np.degrees(limit_rad))
    for s in (-1, 1):
        ax.axhline(s * lim, color="0.3", ls="-.", lw=0.8)
    if len(report.t):
        ax.text(report.t[-1], lim, f" +{lim:.0f} deg limit", va="bottom", ha="right", fontsize=8, color="0.3")
        ax.text(report.t[-1], -lim, f" -{lim:.0f} deg limit", va="top", ha="right", fontsize=8, color="0.3")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("motor angle [deg]")
    ax.set_title(f"Calculated motor angles (cf. paper Fig. 7) - {_source_note(report)}", loc="right", fontsize=10)
    ax.set_ylim(-lim * 1.15, lim * 1.15)
    ax.grid(alpha=0.3)
    _legend_above(ax, 3)
    return _save(fig, path, plt)


def plot_desired_vs_actual(report: RunReport, path: str | Path, k: float) -> Path:
    """The paper's Fig. 8: desired vs actual angle per motor, and the tracking error the gain k
    acts on (desired - actual, own axis: the lag is a fraction of a degree)."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(10, 9.5), sharex=True, constrained_layout=True)
    for n in range(3):
        ax = axes[n]
        ax.plot(report.t, np.degrees(report.desired[:, n]), color=COLORS[n], lw=1.3, label="desired")
        ax.plot(report.t, np.degrees(report.actual[:, n]), color="k", lw=0.8, ls="--", label="actual")
        err = np.degrees(report.desired[:, n] - report.actual[:, n])
        rms = float(np.sqrt(np.mean(err**2))) if len(err) else 0.0
        mx = float(np.abs(err).max()) if len(err) else 0.0
        ax.set_ylabel(f"motor {n + 1} [deg]")
        ax.set_title(f"RMS error {rms:.3f} deg, max {mx:.3f} deg", loc="right", fontsize=8)
        ax.grid(alpha=0.3)
        axes[3].plot(report.t, err, color=COLORS[n], ls=STYLES[n], lw=0.9, label=f"motor {n + 1}")
    _legend_above(axes[0], 2)
    fig.suptitle(
        f"Desired vs actual motor angle (cf. paper Fig. 8), gain k = {k:g} - {_source_note(report)}", fontsize=10
    )
    axes[3].set_ylabel("desired - actual [deg]")
    axes[3].axhline(0.0, color="0.5", lw=0.6)
    axes[3].grid(alpha=0.3)
    _legend_above(axes[3], 3)
    axes[3].set_xlabel("time [s]")
    return _save(fig, path, plt)


def plot_cueing(report: RunReport, path: str | Path) -> Path:
    """Telemetry in (car accelerations) and pose out (heave, roll, pitch before/after the soft limit)."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True, constrained_layout=True)
    t = report.t
    a = report.telemetry
    axes[0].plot(t, a[:, 0], label="a_x (longitudinal, + forward)", lw=0.9)
    axes[0].plot(t, a[:, 1], label="a_y (lateral, + left)", lw=0.9)
    axes[0].plot(t, a[:, 2], label="a_z (vertical, + up)", lw=0.7, alpha=0.8)
    axes[0].set_ylabel("car accel [m/s^2]")
    fig.suptitle(f"Motion cueing: telemetry in, platform pose out - {_source_note(report)}", fontsize=10)
    axes[1].plot(t, report.raw_target[:, 0] * 1e3, color="0.6", lw=0.8, label="heave (cueing)")
    axes[1].plot(t, report.target[:, 0] * 1e3, color="tab:purple", lw=1.0, label="heave (soft-limited)")
    axes[1].set_ylabel("heave [mm]")
    axes[2].plot(t, np.degrees(report.raw_target[:, 1]), color="0.6", lw=0.8, label="roll (cueing)")
    axes[2].plot(t, np.degrees(report.target[:, 1]), color="tab:red", lw=1.0, label="roll (soft-limited)")
    axes[2].set_ylabel("roll [deg] (+ right down)")
    axes[3].plot(t, np.degrees(report.raw_target[:, 2]), color="0.6", lw=0.8, label="pitch (cueing)")
    axes[3].plot(t, np.degrees(report.target[:, 2]), color="tab:brown", lw=1.0, label="pitch (soft-limited)")
    axes[3].set_ylabel("pitch [deg] (+ nose down)")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        _legend_above(ax, 3)
    return _save(fig, path, plt)


def _save(fig: Any, path: str | Path, plt: Any) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_outputs(
    report: RunReport, out_dir: str | Path, limit: float, k: float, motors_csv: bool = True
) -> list[Path]:
    """motors.csv (full float64 precision; skipped with ``motors_csv=False`` when the run streamed
    it), fig7_motor_angles.png, fig8_desired_vs_actual.png, cueing.png."""
    from p3dof.outputs import CsvStream
    from p3dof.runtime.report import MOTORS_COLUMNS

    out = Path(out_dir)
    csv_path = out / "motors.csv"
    if motors_csv:
        with CsvStream(csv_path, MOTORS_COLUMNS) as w:
            for i in range(len(report.t)):
                vals = (report.t[i], *report.desired[i], *report.commanded[i], *report.actual[i], *report.target[i])
                w.write([float(x) for x in vals] + [int(report.active[i])])
    return [
        csv_path,
        plot_motor_angles(report, out / "fig7_motor_angles.png", limit),
        plot_desired_vs_actual(report, out / "fig8_desired_vs_actual.png", k),
        plot_cueing(report, out / "cueing.png"),
    ]
