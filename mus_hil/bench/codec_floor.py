"""The floor for the codec figures: protocol v1's hot frames packed by hand with `struct`.

Written for the default layout on purpose (it is the reference, not the product): the bench
checks it gives the protocol's bytes and values before timing it, so a DBC change that makes it
wrong stops the bench instead of flattering the codec. No range checks (the CRC is checked: the
protocol requires it): that is the floor.
"""

from __future__ import annotations

import struct

from mus_hil.protocol import Frame, JointCommand, JointState, Sync
from mus_hil.protocol.crc import _TABLE

_STATE = struct.Struct("<HbhhB")      # position int24 (low 16, high 8), velocity, torque, counter|status
_COMMAND = struct.Struct("<hB")       # torque int16, mode|counter; then the CRC byte
_SYNC = struct.Struct("<B")


class StructFloor:
    """Hand-packed SYNC, JointState and JointCommand frames for node ids `node_ids`."""

    def __init__(self, node_ids: tuple[int, ...]) -> None:
        self._seed = {n: _TABLE[_TABLE[0xFF ^ ((0x200 + n) & 0xFF)] ^ ((0x200 + n) >> 8)] for n in node_ids}
        self._node_of = {0x180 + n: n for n in node_ids} | {0x200 + n: n for n in node_ids}

    def sync(self, counter: int) -> Frame:
        return Frame(0x080, _SYNC.pack(counter))

    def joint_state(self, s: JointState) -> Frame:
        position = round(s.position / 1e-05)
        return Frame(0x180 + s.node_id, _STATE.pack(position & 0xFFFF, position >> 16, round(s.velocity / 0.001),
                                                     round(s.joint_torque / 0.001),
                                                     (s.counter & 0xF) | (s.status << 4)))

    def command(self, node_id: int, torque: float, mode: int, counter: int) -> Frame:
        body = _COMMAND.pack(round(torque / 0.0001), mode | (counter & 0xF) << 4)
        table = _TABLE
        crc = table[table[table[self._seed[node_id] ^ body[0]] ^ body[1]] ^ body[2]] ^ 0xFF
        return Frame(0x200 + node_id, body + bytes((crc,)))

    def decode(self, arbitration_id: int, data: bytes):
        if arbitration_id == 0x080:
            return Sync(data[0])
        node_id = self._node_of[arbitration_id]
        if arbitration_id < 0x200:
            low, high, velocity, torque, bits = _STATE.unpack(data)
            return JointState(node_id, (high * 65536 + low) * 1e-05, velocity * 0.001, torque * 0.001,
                              bits & 0xF, bits >> 4)
        torque, bits = _COMMAND.unpack_from(data)
        table = _TABLE
        if table[table[table[self._seed[node_id] ^ data[0]] ^ data[1]] ^ data[2]] ^ 0xFF != data[3]:
            raise ValueError("CRC mismatch")
        return JointCommand(node_id, torque * 0.0001, bits & 0xF, bits >> 4)
