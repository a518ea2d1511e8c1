"""What the host knows of a device: its own counters (:class:`DeviceStats`, kept by the link and
the safety layer) and :class:`DeviceReport` (those, the latest STATUS and the handshake:
``p3dof device status``, a run's summary)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["DeviceReport", "DeviceStats"]


@dataclass
class DeviceStats:
    """Host-side counters of one :class:`p3dof.driver.Device` (the link's and its safety layer's)."""

    frames_sent: int = 0
    setpoints_sent: int = 0
    superseded: int = 0
    clamped_limit: int = 0
    clamped_rate: int = 0
    nacks: int = 0
    reconnects: int = 0
    write_errors: int = 0
    dropped_offline: int = 0
    retries: int = 0
    malformed: int = 0
    reader_errors: int = 0


@dataclass
class DeviceReport:
    """What the host knows of the device: its own counters, the device's STATUS, the handshake.

    Attributes:
        host: Host-side counters.
        firmware: Firmware version ``"major.minor.patch"`` (None before the handshake).
        protocol: Protocol version the device speaks.
        positions_deg: Latest reported shaft angles [deg].
        flags: Names of the device flags set.
        device_accepted, device_rejected, device_lost, device_crc_errors, device_framing_errors:
            The device's own counters (None before the first STATUS).
        switches: The inputs that read triggered ("motor1".."motor3", "estop"; devices with switches).
        max_step_rate: The device's maximum microsteps/s per motor (protocol v2 HELLO), else None.
    """

    host: DeviceStats
    firmware: str | None = None
    protocol: int | None = None
    positions_deg: list[float] | None = None
    flags: list[str] | None = None
    device_accepted: int | None = None
    device_rejected: int | None = None
    device_lost: int | None = None
    device_crc_errors: int | None = None
    device_framing_errors: int | None = None
    switches: list[str] | None = None
    max_step_rate: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """Flat plain data (host counters first) for JSON."""
        d: dict[str, Any] = {**self.host.__dict__}
        for k, v in self.__dict__.items():
            if k != "host" and v is not None:
                d["device_flags" if k == "flags" else k] = v
        return d
