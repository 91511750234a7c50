"""Bus errors seen by the controller: a refused send, bus-off and other error frames, garbage."""

from __future__ import annotations

import threading
import uuid

import can
import pytest
from conftest import rig_variant

from firmware_sim.arm import ArmSimulator
from firmware_sim.runner import SimRunner, start_in_thread
from mus_hil.control import make_controller
from mus_hil.errors import EXIT_SAFE_STOP
from mus_hil.session import ControllerSession
from mus_hil.transport import BusPort

DURATION = 0.3          # tracking seconds after a 0.5 s approach


@pytest.fixture(scope="module")
def rig():
    return rig_variant()


class FailingBus(can.BusABC):
    """A virtual bus whose transmit path fails (bus-off) after `ok_sends` frames."""

    def __init__(self, channel, ok_sends):
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.ok_sends = ok_sends
        self.channel_info = "failing"
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        if self.ok_sends <= 0:
            raise can.CanOperationError("Transmit failed: bus-off")
        self.ok_sends -= 1
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), True

    def shutdown(self):
        super().shutdown()
        self.inner.shutdown()


def _bus_session(rig, protocol, channel, controller_bus, name=None):
    arm = ArmSimulator(rig, protocol)
    sim_bus = can.Bus(interface="virtual", channel=channel)
    runner = SimRunner(BusPort(sim_bus), arm)
    thread = start_in_thread(runner)
    session = ControllerSession(BusPort(controller_bus, name), protocol, rig, make_controller("pd", rig),
                                duration=DURATION)
    return session, arm, (runner, thread, sim_bus)


def _close(parts):
    runner, thread, sim_bus = parts
    runner.stop()
    thread.join(5)
    sim_bus.shutdown()


def test_send_failure_is_a_safe_stop_naming_the_bus_error(rig, protocol):
    channel = uuid.uuid4().hex[:8]
    bus = FailingBus(channel, ok_sends=300)
    session, arm, parts = _bus_session(rig, protocol, channel, bus, name=f"virtual:{channel}")
    try:
        result = session.run()
    finally:
        _close(parts)
        bus.shutdown()
    assert not result.completed and result.exit_code == EXIT_SAFE_STOP
    assert result.reason.startswith("bus error: send of 0x") and "bus-off" in result.reason
    assert f" on virtual:{channel} failed" in result.reason                    # the bus is named
    assert result.counters["safe_stop_send_failed"] == 1     # the stop frames could not go out either


def test_bus_off_error_frame_is_a_safe_stop_and_other_error_frames_are_counted(rig, protocol):
    channel = uuid.uuid4().hex[:8]
    bus = can.Bus(interface="virtual", channel=channel)
    session, arm, parts = _bus_session(rig, protocol, channel, bus)
    injector = can.Bus(interface="virtual", channel=channel)

    def inject():
        while arm.cycles < 100:
            threading.Event().wait(0.002)
        for _ in range(3):
            injector.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))  # controller problem
        while arm.cycles < 200:
            threading.Event().wait(0.002)
        injector.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))      # bus-off

    thread = threading.Thread(target=inject)
    thread.start()
    try:
        result = session.run()
    finally:
        thread.join(10)
        injector.shutdown()
        _close(parts)
        bus.shutdown()
    assert not result.completed and result.exit_code == EXIT_SAFE_STOP
    assert result.reason == "bus error: the CAN controller reported bus-off (error frame)"
    assert result.counters["bus_error_frames"] == 3


def test_garbage_frames_are_counted_and_never_crash_the_run(rig, protocol):
    """Unknown ids, wrong DLCs, extended ids and a node the rig does not have, flooding the bus:
    counted by controller and nodes alike, the run goes on."""
    channel = uuid.uuid4().hex[:8]
    bus = can.Bus(interface="virtual", channel=channel)
    session, arm, parts = _bus_session(rig, protocol, channel, bus)
    babbler = can.Bus(interface="virtual", channel=channel)
    done = threading.Event()
    garbage = [can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False),
               can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False),       # wrong DLC
               can.Message(arbitration_id=0x183, data=b"\x00" * 8, is_extended_id=False),     # node 3
               can.Message(arbitration_id=0x181, data=b"\x00" * 8, is_extended_id=True)]

    def babble():
        while not done.is_set():
            for message in garbage:
                babbler.send(message)
            done.wait(0.001)

    thread = threading.Thread(target=babble)
    thread.start()
    try:
        result = session.run()
    finally:
        done.set()
        thread.join(5)
        babbler.shutdown()
        _close(parts)
        bus.shutdown()
    assert result.completed, result.reason
    assert result.counters["unknown_id"] > 0 and result.counters["bad_dlc"] > 0
    assert arm.counters["bad_dlc"] > 0 and arm.counters["unknown_id"] > 0
    # (bad frames on a node's own command id are the node's business: too many in a row fault it,
    # test_faults_node.py)


def test_draining_what_slipped_past_the_filters_leaves_a_non_socketcan_bus_alone():
    from mus_hil.transport import drain_unfiltered, open_bus
    bus = open_bus("virtual:drain_check", receive_ids=[0x181])
    try:
        assert drain_unfiltered(bus) == 0          # no kernel socket: nothing to drain
    finally:
        bus.shutdown()
