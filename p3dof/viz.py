"""Plots (matplotlib, Agg backend: no display needed). Degrees and millimetres, labelled."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_cueing", "plot_desired_vs_actual", "plot_motor_angles"]

COLORS = ("tab:blue", "tab:orange", "tab:green")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_motor_angles(report, path: str | Path, limit_rad: float) -> Path:
    """The paper's Fig. 7: calculated (desired) motor angles over the session."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    for n in range(3):
        ax.plot(report.t, np.degrees(report.desired[:, n]), color=COLORS[n], lw=1.0, label=f"motor {n + 1}")
    lim = np.degrees(limit_rad)
    for s in (-1, 1):
        ax.axhline(s * lim, color="0.3", ls="--", lw=0.8)
    ax.text(report.t[-1], lim, f" +{lim:.0f} deg limit", va="bottom", ha="right", fontsize=8, color="0.3")
    ax.text(report.t[-1], -lim, f" -{lim:.0f} deg limit", va="top", ha="right", fontsize=8, color="0.3")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("motor angle [deg]")
    ax.set_title("Calculated motor angles (cf. paper Fig. 7)")
    ax.set_ylim(-lim * 1.15, lim * 1.15)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", ncol=3)
    return _save(fig, path, plt)


def plot_desired_vs_actual(report, path: str | Path, k: float) -> Path:
    """The paper's Fig. 8: desired vs actual (stepper model) angle per motor."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, constrained_layout=True)
    for n, ax in enumerate(axes):
        ax.plot(report.t, np.degrees(report.desired[:, n]), color=COLORS[n], lw=1.2, label="desired")
        ax.plot(report.t, np.degrees(report.actual[:, n]), color="k", lw=0.8, ls="--", label="actual (stepper model)")
        err = np.degrees(report.desired[:, n] - report.actual[:, n])
        ax.set_ylabel(f"motor {n + 1} [deg]")
        ax.text(
            0.99,
            0.95,
            f"RMS error {np.sqrt(np.mean(err**2)):.2f} deg, max {np.abs(err).max():.2f} deg",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
        )
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", ncol=2, fontsize=8)
    axes[0].set_title(f"Desired vs actual motor angle (cf. paper Fig. 8), gain k = {k:g}")
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path, plt)


def plot_cueing(report, path: str | Path) -> Path:
    """Telemetry in (car accelerations, rates) and pose out (heave, roll, pitch)."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True, constrained_layout=True)
    t = report.t
    a = report.telemetry
    axes[0].plot(t, a[:, 0], label="a_x (longitudinal)", lw=0.9)
    axes[0].plot(t, a[:, 1], label="a_y (lateral, + left)", lw=0.9)
    axes[0].plot(t, a[:, 2], label="a_z (vertical)", lw=0.7, alpha=0.8)
    axes[0].set_ylabel("car accel [m/s^2]")
    axes[0].set_title("Motion cueing: telemetry in, platform pose out")
    axes[1].plot(t, report.raw_target[:, 0] * 1e3, color="0.6", lw=0.8, label="heave (cueing)")
    axes[1].plot(t, report.target[:, 0] * 1e3, color="tab:purple", lw=1.0, label="heave (soft-limited)")
    axes[1].set_ylabel("heave [mm]")
    axes[2].plot(t, np.degrees(report.raw_target[:, 1]), color="0.6", lw=0.8, label="roll (cueing)")
    axes[2].plot(t, np.degrees(report.target[:, 1]), color="tab:red", lw=1.0, label="roll (soft-limited), + right down")
    axes[2].set_ylabel("roll [deg]")
    axes[3].plot(t, np.degrees(report.raw_target[:, 2]), color="0.6", lw=0.8, label="pitch (cueing)")
    axes[3].plot(
        t, np.degrees(report.target[:, 2]), color="tab:brown", lw=1.0, label="pitch (soft-limited), + nose down"
    )
    axes[3].set_ylabel("pitch [deg]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    return _save(fig, path, plt)


def _save(fig, path, plt) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
