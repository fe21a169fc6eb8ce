"""One small error tree for every device driver.

DeviceError
  DeviceTimeout      no answer / no data within the allowed time
    HeartbeatLost    a device's heartbeat stopped
  DeviceFault        the device reports a fault (CiA 402 fault, EMCY, channel fault, overload)
  ProtocolError      malformed, out-of-sequence or checksum-failed data; unexpected answer
  ConfigurationError the driver was given an impossible configuration

Every error carries ``device`` (a short name such as "drive", "inclinometer", "strip", "loadcells") and a
``user_message`` that says what is wrong and what to do. drivers cannot import the station, so station/errors.py
registers ``DeviceError`` as a virtual subclass of ``station.errors.UserFacingError`` (the project's one test for
an error shown to the operator).
"""

from __future__ import annotations


class DeviceError(Exception):
    def __init__(self, device: str, message: str, hint: str = ""):
        self.device = device
        self.hint = hint
        text = f"{device}: {message}"
        if hint:
            text += f" ({hint})"
        super().__init__(text)
        self.user_message = text


class DeviceTimeout(DeviceError):  # noqa: N818 (a timeout is the condition, named as operators say it)
    pass


class HeartbeatLost(DeviceTimeout):
    pass


class DeviceFault(DeviceError):  # noqa: N818
    pass


class ProtocolError(DeviceError):
    pass


class ConfigurationError(DeviceError):
    pass
