"""Protocol v1: DBC-defined CANopen-style frames, pure encode/decode."""

from mus_hil.protocol.messages import (  # noqa: F401
    CommandMode, Emcy, Frame, Heartbeat, JointCommand, JointState, JointStatus, Nmt, NmtCommand,
    NmtState, StatusBit, Sync)
from mus_hil.protocol.protocol import DbcSource, Protocol, default_dbc_path, load_dbc_text  # noqa: F401
