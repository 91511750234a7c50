"""Joint-module fault codes and their CiA 301 emergency error codes."""

from __future__ import annotations

from enum import IntEnum


class Fault(IntEnum):
    """Vendor fault codes (EMCY byte 3); FaultBits carries bit (code - 1)."""

    COMMAND_WATCHDOG = 1    # no valid RPDO1 within the watchdog time while enabled (simulated time)
    BAD_FRAMES = 2          # too many consecutive CRC / alive-counter / length errors
    POSITION_LIMIT = 3
    VELOCITY_LIMIT = 4
    IDLE_WATCHDOG = 5       # enabled but no SYNC or command for the idle watchdog (wall) time

    @property
    def bit(self) -> int:
        return 1 << (self.value - 1)


# CiA 301 / CiA 402 emergency error codes and error-register bits (0x01 generic, 0x10 communication).
EMCY_CODES: dict[Fault, tuple[int, int]] = {
    Fault.COMMAND_WATCHDOG: (0x8250, 0x11),   # RPDO timeout
    Fault.BAD_FRAMES: (0x8200, 0x11),         # protocol error
    Fault.POSITION_LIMIT: (0x8612, 0x01),     # reference limit (CiA 402)
    Fault.VELOCITY_LIMIT: (0x8400, 0x01),     # velocity speed controller (CiA 402)
    Fault.IDLE_WATCHDOG: (0x8130, 0x11),      # life guard / heartbeat error
}
EMCY_ERROR_RESET = 0x0000
