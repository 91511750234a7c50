"""Realtime: what is not a cycle's answer travels and is read between cycles, not in its window.

The simulated modules answer a SYNC with their samples alone and send their periodic status after
the period's first command; their runner leaves its housekeeping tick until the controller has
had the answer; the controller acts on frames waiting between cycles in the timer's spin before
the next SYNC.
"""

from __future__ import annotations

from collections import Counter

import pytest

from firmware_sim.arm import ArmSimulator
from firmware_sim.faults import Fault
from firmware_sim.runner import SimRunner
from mus_hil.cycle_clock import DriftFreeTimer
from mus_hil.cycle_receive import FrameReader
from mus_hil.drives.mus_joint import MusJointDrive
from mus_hil.errors import SafeStop
from mus_hil.node_supervisor import NodeSupervisor
from mus_hil.protocol import CommandMode, Emcy, JointStatus, NmtCommand, NmtState

STATUS_EVERY = 10       # the default rig: status at 100 Hz, 1 kHz cycle


def kinds(protocol, frames) -> list[str]:
    return [type(protocol.decode(f.arbitration_id, f.data)).__name__ for f in frames]


def started(rig, protocol, mode: str) -> ArmSimulator:
    arm = ArmSimulator(rig, protocol, mode=mode)
    arm.boot(0.0)
    arm.handle(protocol.nmt(NmtCommand.START, 0), 0.0)
    return arm


def answers_to_syncs(arm, protocol, count: int) -> list[list]:
    return [arm.handle(protocol.sync(k), k * 1e-3) for k in range(1, count + 1)]


def test_a_realtime_sync_answer_is_the_samples_and_the_status_follows_the_last_command(rig, protocol):
    assert rig.firmware.status_period == pytest.approx(STATUS_EVERY * rig.cycle_period)
    arm = started(rig, protocol, "realtime")
    answers = answers_to_syncs(arm, protocol, STATUS_EVERY)
    assert all(kinds(protocol, a) == ["JointState", "JointState"] for a in answers)
    now = STATUS_EVERY * 1e-3 + 2e-4
    assert arm.handle(protocol.command(1, 0.0, CommandMode.IDLE, 1), now) == []
    assert arm.tick(now) == []                 # a tick between the commands leaves it too
    after_last = arm.handle(protocol.command(2, 0.0, CommandMode.IDLE, 1), now)
    status = [protocol.decode(f.arbitration_id, f.data) for f in after_last]
    assert [type(s) for s in status] == [JointStatus, JointStatus] and [s.node_id for s in status] == [1, 2]
    assert arm.handle(protocol.command(1, 0.0, CommandMode.IDLE, 2), now) == []     # sent once


def test_without_the_commands_the_status_goes_at_a_tick_half_a_period_after_the_sync(rig, protocol):
    arm = started(rig, protocol, "realtime")
    answers_to_syncs(arm, protocol, STATUS_EVERY)
    synced = STATUS_EVERY * 1e-3
    arm.handle(protocol.command(1, 0.0, CommandMode.IDLE, 1), synced + 1e-4)      # node 2's is lost
    assert "JointStatus" not in kinds(protocol, arm.tick(synced + 4e-4))
    assert "JointStatus" in kinds(protocol, arm.tick(synced + 5e-4))
    assert "JointStatus" not in kinds(protocol, arm.tick(synced + 6e-4))


def test_lockstep_keeps_the_status_in_the_sync_answer(rig, protocol):
    arm = started(rig, protocol, "lockstep")
    answers = answers_to_syncs(arm, protocol, STATUS_EVERY)
    assert kinds(protocol, answers[-1]) == ["JointState", "JointState", "JointStatus", "JointStatus"]
    assert not arm.tick_waits_for_answer


class _ScriptedArm:
    """Records what the runner calls, in order."""

    mode = "lockstep"

    def __init__(self, waits: bool) -> None:
        self.tick_waits_for_answer = waits
        self.calls: list[str] = []

    def boot(self, now):
        return []

    def handle(self, frame, now):
        self.calls.append("handle")
        return [frame]

    def tick(self, now):
        self.calls.append("tick")
        return []

    def excuse_stall(self, seconds):
        pass


class _ScriptedPort:
    def __init__(self, arm: _ScriptedArm, frames: list) -> None:
        self.arm, self.frames, self.runner = arm, list(frames), None

    def send(self, frame):
        self.arm.calls.append("send")

    def recv(self, timeout):
        self.arm.calls.append("recv")
        if self.frames:
            return self.frames.pop(0)
        self.runner.stop()
        return None


def run_once(protocol, waits: bool, times: list[float]) -> list[str]:
    arm = _ScriptedArm(waits)
    port = _ScriptedPort(arm, [protocol.sync(1)])
    clock = iter(times)
    runner = SimRunner(port, arm, clock=lambda: next(clock, times[-1]), tick_interval=1e-3)
    port.runner = runner
    runner.run()
    assert runner.error is None
    return arm.calls


def test_the_runner_ticks_after_the_receiver_had_the_answer(protocol):
    # boot at 0: the first tick is due at once, and the SYNC arrives then.
    assert run_once(protocol, False, [0.0]) == ["recv", "handle", "send", "tick", "recv"]
    assert run_once(protocol, True, [0.0]) == ["recv", "handle", "send", "recv", "tick"]


def test_a_tick_waits_for_an_answer_at_most_one_tick_interval(protocol):
    # The tick, due at 0, is a whole interval overdue when the SYNC arrives at 1.5 ms: not put off.
    assert run_once(protocol, True, [0.0, 0.0, 0.0, 1.5e-3]) == ["recv", "handle", "send", "tick", "recv"]


class _QueuedPort:
    def __init__(self, frames: list) -> None:
        self.frames = list(frames)

    def recv(self, timeout):
        return self.frames.pop(0) if self.frames else None


def reader_on(rig, protocol, frames: list) -> tuple[FrameReader, NodeSupervisor, _QueuedPort]:
    counters: Counter[str] = Counter()
    supervisor = NodeSupervisor(rig.node_ids, lambda: 0.0, 1.0, "test", counters)
    port = _QueuedPort(frames)
    reader = FrameReader(port, MusJointDrive(protocol, rig.node_ids), supervisor, None, None, counters,
                         lambda: 0.0, lambda kind, message: None)
    return reader, supervisor, port


def test_the_controller_acts_on_waiting_frames_up_to_the_first_sample(rig, protocol):
    status = protocol.joint_status(JointStatus(1, 0.5, 35.0, 24.0, 0, 1))
    beat = protocol.heartbeat(2, NmtState.OPERATIONAL)
    sample = protocol.joint_state_frame(1, 0.1, 0.0, 0.0, 3, 0)
    later = protocol.joint_status(JointStatus(2, 0.5, 35.0, 24.0, 0, 1))
    reader, supervisor, port = reader_on(rig, protocol, [status, beat, sample, later])
    reader.act_on_waiting()
    assert supervisor.reports[1].protocol_version == 1 and 2 not in supervisor.reports
    assert supervisor.missing(NmtState.OPERATIONAL) == [1]          # node 2's heartbeat was heard
    assert port.frames == [later]                                  # not read past the sample
    reader.act_on_waiting()                                        # the backlog waits for the gather
    assert port.frames == [later]
    assert reader.next_frame(0.0) == sample                        # kept back, in order


def test_a_fault_waiting_between_cycles_stops_the_run_before_the_next_sync(rig, protocol):
    emcy = protocol.emcy(Emcy(2, 0x8400, 0x01, int(Fault.VELOCITY_LIMIT), 0))
    reader, _, _ = reader_on(rig, protocol, [emcy])
    with pytest.raises(SafeStop, match="node 2"):
        reader.act_on_waiting()


class _SpinClock:
    """Time that passes by a sleep, and by 10 µs per look at the clock (the spin)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1e-5
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_the_timer_calls_its_before_due_hook_in_the_spin_only():
    clock = _SpinClock()
    timer = DriftFreeTimer(1e-3, clock, clock.sleep, spin=2e-4)
    seen: list[float] = []
    timer.before_due = lambda: seen.append(clock.now)
    timer.start(0.0)
    slots = [timer.next_slot() for _ in range(5)]
    assert len(seen) == 4           # slot 0 is due at the start: no spin before it
    assert all(s.due - 2e-4 <= t < s.due for s, t in zip(slots[1:], seen))
    unspun = DriftFreeTimer(1e-3, clock, clock.sleep, spin=0.0)
    unspun.before_due = lambda: seen.append(-1.0)
    unspun.start()
    unspun.next_slot()
    assert -1.0 not in seen         # without a spin there is no time before the SYNC to use


def test_before_enabling_with_syncs_alone_the_status_still_goes_out(rig, protocol):
    """Start-up: SYNCs and no commands, each tick right after a SYNC's answer (the runner's
    overdue tick): the start-up checks need every node's status within a period or two."""
    arm = ArmSimulator(rig, protocol, mode="realtime")
    arm.boot(0.0)
    sent = []
    for k in range(1, 3 * STATUS_EVERY + 2):       # the third status goes at the SYNC after its own
        now = k * 1e-3
        sent += kinds(protocol, arm.handle(protocol.sync(k), now))
        sent += kinds(protocol, arm.tick(now))
    assert sent.count("JointStatus") == 3 * 2
