"""``p3dof.driver.DeviceSink``: the pipeline sink that streams to a :class:`p3dof.driver.Device`."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from p3dof.driver.device import Device
from p3dof.exceptions import DeviceError, DeviceLostError
from p3dof.model.limits import MotorLimits
from p3dof.runtime.sinks import Sink

if TYPE_CHECKING:
    from p3dof.model.rig import Rig

__all__ = ["DeviceSink"]


class DeviceSink(Sink):
    """Pipeline sink that streams to a :class:`Device` (with the run's limits) and reports its
    measured positions.

    Args:
        url: The device's pyserial URL.
        grace: A link down for longer than this [s] raises :class:`DeviceLostError` from
            :meth:`write` (the pipeline ends the run: the platform's state is unknown).
        rig: A :class:`p3dof.model.rig.Rig`: actuators, link settings and the device watchdog come from it.
        **kw: Further :class:`Device` arguments.
    """

    name = "device"

    def __init__(self, url: str, grace: float = 2.0, rig: Rig | None = None, **kw: Any) -> None:
        super().__init__()
        self.url = url
        self.grace = float(grace)
        self.rig = rig
        self.kw = kw
        self.device: Device | None = None

    def open(self, limits: MotorLimits) -> None:
        super().open(limits)
        if self.rig is not None:  # actuators, link and device watchdog from the rig file, the run's limits
            self.device = Device.from_rig(self.rig, self.url, limits=limits, **self.kw)
        else:
            self.device = Device(self.url, limits=limits, **self.kw)
        self.device.open()
        self.name = f"device {self.url}"
        self.frame_latency = self.device.frame_latency

    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray | None:
        dev = self.device
        assert dev is not None, "DeviceSink.write before open"
        lost = dev.lost_for()
        if lost > self.grace:
            raise DeviceLostError(self.url, time.monotonic() - lost, lost)
        if not self.estopped:
            try:
                dev.send_setpoint(commanded, arrival=self.arrival)
            except DeviceError:
                if not self.estopped:  # not the e-stop landing between the check and the send
                    raise
        return dev.positions

    def close(self) -> None:
        if self.device is not None:
            self.device.close(park=self.device.lost_for() == 0.0)

    def estop(self) -> None:
        """ESTOP to the device now (ahead of anything queued); setpoints are dropped until reset."""
        super().estop()
        if self.device is not None:
            self.device.estop()

    def reset_estop(self) -> None:
        if self.device is not None:
            self.device.reset_estop()
        super().reset_estop()

    def stats(self) -> dict[str, Any]:
        return self.device.report().as_dict() if self.device else {}
