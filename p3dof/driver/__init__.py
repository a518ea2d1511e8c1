"""Hardware driver: serial protocol (pure functions), pyserial device driver, device emulator."""

from .device import Device, DeviceError, DeviceSink, DeviceTimeout, ProtocolMismatchError
from .protocol import PROTOCOL_VERSION, Config, Parser, ProtocolError

__all__ = [
    "PROTOCOL_VERSION",
    "Config",
    "Device",
    "DeviceError",
    "DeviceSink",
    "DeviceTimeout",
    "Parser",
    "ProtocolError",
    "ProtocolMismatchError",
]
