"""Hardware driver: serial protocol (pure functions), the link, the device driver and its pipeline
sink, the device emulator."""

from p3dof.driver.device import Device
from p3dof.driver.protocol import PROTOCOL_VERSION, Config, Parser, ProtocolError, Refusal
from p3dof.driver.sink import DeviceSink
from p3dof.exceptions import DeviceError, DeviceRefusedError, DeviceTimeout, ProtocolMismatchError

__all__ = [
    "PROTOCOL_VERSION",
    "Config",
    "Device",
    "DeviceError",
    "DeviceRefusedError",
    "DeviceSink",
    "DeviceTimeout",
    "Parser",
    "ProtocolError",
    "ProtocolMismatchError",
    "Refusal",
]
