"""Hardware driver: serial protocol (pure functions), pyserial device driver, device emulator."""

from p3dof.driver.device import Device, DeviceError, DeviceSink, DeviceTimeout, ProtocolMismatchError
from p3dof.driver.protocol import PROTOCOL_VERSION, Config, Parser, ProtocolError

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
