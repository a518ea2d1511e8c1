"""The gain study: how the paper's motor gain k changes the stepper model's tracking on a run
already made (``demo`` and ``assess`` print it beside the run's own figure)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from p3dof.model.limits import MotorLimits
from p3dof.runtime.motor import StepperBank, StepperSettings
from p3dof.runtime.pipeline import command_law
from p3dof.runtime.report import RunReport, tracking_rms_deg

__all__ = ["GainPoint", "gain_study"]


@dataclass(frozen=True)
class GainPoint:
    """RMS tracking error of the stepper model [deg] with gain ``k``."""

    k: float
    rms_deg: float


def gain_study(
    report: RunReport,
    limits: MotorLimits,
    ks: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0),
    settings: StepperSettings | None = None,
) -> list[GainPoint]:
    """RMS tracking error [deg] of the stepper model for several gains k on the same desired run.

    The same :func:`command_law` and tick period (``1 / rate``) as the pipeline, so for the run's
    own k (and a simulated sink with the same ``settings``) the figure equals the run summary's
    ``tracking_rms_deg``.
    """
    out: list[GainPoint] = []
    dt = 1.0 / report.summary.rate_hz
    for k in ks:
        bank = StepperBank(settings)
        prev = np.zeros(3)
        act = np.zeros(3)
        acts = np.empty_like(report.desired)
        vel = np.zeros(3)
        for i, d in enumerate(report.desired):
            cmd = command_law(d, act, prev, k, limits, dt, vel)
            vel = (cmd - prev) / dt
            prev = cmd
            act = bank.update(prev, dt)
            acts[i] = act
        out.append(GainPoint(float(k), tracking_rms_deg(report.desired, acts) if len(acts) else 0.0))
    return out
