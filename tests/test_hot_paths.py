"""Fast paths give the same numbers as the plain code they replace."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest

from firmware_sim.arm import ArmSimulator
from firmware_sim.module import JointModule
from mus_hil.control.base import Measurement
from mus_hil.protocol import (
    CommandMode, Emcy, Heartbeat, JointCommand, JointState, JointStatus, Nmt, NmtState, Protocol, StatusBit,
    Sync)
from mus_hil.protocol.construct import fast_constructor
from mus_hil.rig import load_rig


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def test_plant_readings_are_q_v_and_joint_torque():
    rig = load_rig()
    plant = ArmSimulator(rig, Protocol.load(None, rig.node_ids)).plant
    for k in range(50):
        plant.step((0.05 * math.sin(k / 7), -0.03), rig.cycle_period)
    q, v, tau = plant.readings()
    assert [_bits(x) for x in q] == [_bits(float(x)) for x in plant.q]
    assert [_bits(x) for x in v] == [_bits(float(x)) for x in plant.v]
    assert [_bits(x) for x in tau] == [_bits(float(x)) for x in plant.joint_torque()]
    q.append(1.0)
    assert len(plant.q) == 2          # copies


@pytest.mark.parametrize("torque", [0.0, -0.0, 0.3, -0.3, 2.0, -2.0, 1e9, -1e9, math.inf, -math.inf, math.nan])
def test_applied_torque_is_the_clamped_command(torque):
    rig = load_rig()
    module = JointModule(1, rig.modules[0].limits, rig.firmware)
    module.state, module.command_mode, module.last_command_time = NmtState.OPERATIONAL, CommandMode.TORQUE, 0.0
    module.command_torque = torque
    limit = rig.modules[0].limits.torque
    assert _bits(module.applied_torque()) == _bits(min(max(torque, -limit), limit))
    assert module.status_bits() == StatusBit.TORQUE_ENABLED
    module.faults = 1
    assert module.applied_torque() == 0.0 and module.status_bits() == StatusBit.BRAKE | StatusBit.FAULT


MESSAGE_VALUES = [
    (JointState, (1, 0.25, -1.5, 0.125, 3, 1)),
    (JointCommand, (2, -0.3, 1, 7)),
    (Sync, (17,)),
    (Nmt, (1, 0)),
    (Heartbeat, (2, 5)),
    (Emcy, (1, 0x8250, 0x11, 1, 25)),
    (JointStatus, (2, 1.5, 35.0, 24.0, 3, 1)),
    (Measurement, ((0.1, -0.2), (0.0, 1.5), (3.3, 0.6))),
]


@pytest.mark.parametrize("cls, values", MESSAGE_VALUES, ids=lambda x: getattr(x, "__name__", ""))
def test_fast_constructor_builds_what_the_class_builds(cls, values):
    built = fast_constructor(cls)(*values)
    expected = cls(*values)
    assert type(built) is cls and built == expected and hash(built) == hash(expected)
    assert repr(built) == repr(expected)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(built, dataclasses.fields(cls)[0].name, 9)
    assert dataclasses.replace(built) == expected


def test_fast_constructor_leaves_classes_with_post_init_alone():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: int

        def __post_init__(self):
            if self.x < 0:
                raise ValueError("negative")

    assert fast_constructor(Checked) is Checked


def test_the_drives_sample_decoders_give_what_interpret_gives():
    import random

    from mus_hil.drives.mus_joint import MusJointDrive
    from mus_hil.errors import FrameError
    from mus_hil.protocol import Frame

    rig = load_rig()
    protocol = Protocol.load(None, rig.node_ids)
    drive = MusJointDrive(protocol, rig.node_ids)
    decoders = drive.sample_decoders()
    assert sorted(decoders) == sorted(protocol.joint_state(JointState(n, 0.0, 0.0, 0.0, 0, 0)).arbitration_id
                                      for n in rig.node_ids)
    rng = random.Random(5)
    for _ in range(300):
        frame_id = rng.choice(sorted(decoders))
        data = bytes(rng.getrandbits(8) for _ in range(rng.choice((8, 8, 8, 7, 0))))
        try:
            expected = drive.interpret(Frame(frame_id, data))
        except FrameError as exc:
            with pytest.raises(type(exc)):
                decoders[frame_id](data)
            continue
        assert decoders[frame_id](data) == expected


def test_an_own_frame_is_recognised_once_per_copy_sent_and_never_after_it_left_the_window():
    from collections import Counter

    from mus_hil.cycle_receive import OWN_ECHO_WINDOW, FrameReader
    from mus_hil.drives.mus_joint import MusJointDrive
    from mus_hil.errors import SafeStop

    rig = load_rig()
    protocol = Protocol.load(None, rig.node_ids)
    counters: Counter[str] = Counter()
    reader = FrameReader(None, MusJointDrive(protocol, rig.node_ids), None, None, None, counters,
                         lambda: 0.0, lambda kind, message: None)
    frame = protocol.command(1, 0.25, CommandMode.TORQUE, 3)
    reader.sent(frame)
    reader.sent(frame)
    assert reader.dispatch(frame) is None and reader.dispatch(frame) is None
    assert counters["own_echo"] == 2
    with pytest.raises(SafeStop, match="another sender"):
        reader.dispatch(frame)          # a third copy was never sent
    for k in range(OWN_ECHO_WINDOW):
        reader.sent(protocol.command(2, 0.001 * k, CommandMode.TORQUE, k & 0xF))
    assert (frame.arbitration_id, frame.data) not in reader._sent       # left the window, nothing below zero
    with pytest.raises(SafeStop, match="another sender"):
        reader.dispatch(frame)


_MESSAGE_FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel",
                   "dlc", "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")


@pytest.mark.parametrize("data", [b"", bytes(range(8)), b"\xff\x00\x7f"])
def test_an_outgoing_message_deep_copies_to_what_python_can_copies(data):
    import copy

    import can

    from mus_hil.protocol.messages import Frame
    from mus_hil.transport import to_message

    ours = to_message(Frame(0x181, data, 0.0))
    plain = can.Message(arbitration_id=0x181, data=data, is_extended_id=False, check=False)
    for channel in (None, "vcan0", 3):
        ours.channel = plain.channel = channel
        ours.timestamp = plain.timestamp = 12.5
        copied, reference = copy.deepcopy(ours), copy.deepcopy(plain)
        assert type(copied) is can.Message
        assert {f: getattr(copied, f) for f in _MESSAGE_FIELDS} == {f: getattr(reference, f) for f in _MESSAGE_FIELDS}
        assert copied.data is not ours.data and type(copied.data) is bytearray
        copied.data[:0] = b"\x01"          # the copy's buffer is its own
        assert bytes(ours.data) == data


def test_python_can_s_virtual_bus_delivers_an_outgoing_message_intact():
    import can

    from mus_hil.protocol.messages import Frame
    from mus_hil.transport import BusPort

    with can.Bus(interface="virtual", channel="hot-path-copy") as a, \
            can.Bus(interface="virtual", channel="hot-path-copy") as b:
        BusPort(a).send(Frame(0x201, b"\x10\x20\x30", 0.0))
        frame = BusPort(b).recv(1.0)
    assert (frame.arbitration_id, frame.data) == (0x201, b"\x10\x20\x30")


def test_a_virtual_bus_port_echoes_only_when_its_bus_receives_its_own_messages():
    import can

    from mus_hil.transport import BusPort
    quiet = can.Bus(interface="virtual", channel="echo_check_quiet")
    loud = can.Bus(interface="virtual", channel="echo_check_loud", receive_own_messages=True)
    try:
        assert BusPort(quiet).echoes is False
        assert getattr(BusPort(loud), "echoes", True) is True
    finally:
        quiet.shutdown()
        loud.shutdown()
