"""The controller's run: start-up sequence, the cycle loop, and the one safe-stop path.

Lockstep: send SYNC k, wait for every node's JointState of cycle k, compute, send commands, and
go on at once (simulated time advances by one period per SYNC). Realtime: the same, but SYNC k is
sent at wall time k·T on a drift-free schedule. The loop knows nothing about python-can: it talks
through a Port.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from mus_hil.control.base import ControlLaw, ControlOutput, Measurement
from mus_hil.errors import EXIT_STOPPED, FrameError, SafeStop
from mus_hil.metrics import TrackingMetrics
from mus_hil.ports import Port
from mus_hil.protocol import (
    CommandMode, Emcy, Frame, Heartbeat, JointState, JointStatus, NmtCommand, NmtState, Protocol,
    StatusBit)
from mus_hil.rig import RigConfig
from mus_hil.trajectory import Reference, RunReference, SineTrajectory


@dataclass
class CycleRecord:
    """One control cycle as the controller saw it (for recorders and experiments)."""

    cycle: int
    time: float
    tracking: bool
    measurement: Measurement
    reference: Reference
    output: ControlOutput
    torque: tuple[float, ...]          # as sent, after saturation


class SessionObserver:
    """Hooks for recorders and experiments; all optional."""

    def on_cycle(self, record: CycleRecord) -> None: ...
    def on_event(self, kind: str, message: str) -> None: ...


@dataclass
class RunResult:
    completed: bool
    reason: str
    exit_code: int
    cycles: int
    metrics: TrackingMetrics
    counters: dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0


class ControllerSession:
    def __init__(self, port: Port, protocol: Protocol, rig: RigConfig, law: ControlLaw, *,
                 mode: str = "lockstep", duration: float = 10.0,
                 observer: SessionObserver | None = None,
                 wall_clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        self.port = port
        self.protocol = protocol
        self.rig = rig
        self.law = law
        self.mode = mode
        self.duration = duration
        self.observer = observer or SessionObserver()
        self.wall = wall_clock
        self.sleep = sleep
        self.node_ids = rig.node_ids
        self.period = rig.cycle_period
        self.counters: Counter[str] = Counter()
        self.metrics = TrackingMetrics(len(self.node_ids))
        self.stop_requested: str | None = None     # set from a signal handler
        self._index = {n: i for i, n in enumerate(self.node_ids)}
        self._nmt_state: dict[int, int] = {}
        self._last_heard: dict[int, float] = {}
        self._status: dict[int, JointStatus] = {}
        self._command_counter = 0
        self._sync_counter = 0
        self._states: list[JointState | None] = [None] * len(self.node_ids)
        self._last_torque = tuple(0.0 for _ in self.node_ids)
        self.cycles = 0

    # ---- public ------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Start up, track, stop safely. Never leaves the nodes enabled."""
        started = self.wall()
        try:
            self._start_up()
            self._cycle_loop()
        except SafeStop as stop:
            self._safe_stop(stop.reason)
            return self._result(False, stop.reason, stop.exit_code, started)
        except BaseException:
            self._safe_stop("internal error")
            raise
        self._safe_stop("run complete")
        return self._result(True, "run complete", 0, started)

    def request_stop(self, reason: str) -> None:
        self.stop_requested = reason

    # ---- start-up ----------------------------------------------------------------------
    def _start_up(self) -> None:
        timeout = self.rig.safety.startup_timeout
        self._wait_for(lambda: all(n in self._nmt_state for n in self.node_ids), timeout,
                       lambda missing: f"no heartbeat from node(s) {missing} within {timeout:g} s",
                       lambda: [n for n in self.node_ids if n not in self._nmt_state])
        self.observer.on_event("start", f"nodes {list(self.node_ids)} present; NMT start")
        self.port.send(self.protocol.nmt(NmtCommand.START, 0))
        self._wait_for(lambda: all(self._nmt_state.get(n) == NmtState.OPERATIONAL for n in self.node_ids),
                       timeout, lambda missing: f"node(s) {missing} did not enter OPERATIONAL "
                       f"within {timeout:g} s",
                       lambda: [n for n in self.node_ids if self._nmt_state.get(n) != NmtState.OPERATIONAL])

    def _wait_for(self, done, timeout, message, missing) -> None:
        deadline = self.wall() + timeout
        while not done():
            self._check_stop()
            remaining = deadline - self.wall()
            if remaining <= 0:
                raise SafeStop(message(", ".join(str(n) for n in missing())))
            frame = self.port.recv(min(remaining, 0.05))
            if frame is not None:
                self._dispatch(frame)

    # ---- cycles ------------------------------------------------------------------------
    def _cycle_loop(self) -> None:
        reference_of: RunReference | None = None
        approach = self.rig.trajectory.approach_s
        total = round((approach + self.duration) / self.period)
        next_sync = self.wall()
        for cycle in range(total + 1):
            self._check_stop()
            if self.mode == "realtime":
                next_sync = self._wait_until(next_sync)
            self._send_sync()
            measurement = self._collect_feedback(cycle)
            t = cycle * self.period
            if reference_of is None:
                reference_of = RunReference(SineTrajectory(self.rig.trajectory), measurement.position, approach)
            reference, tracking = reference_of(t)
            output = self.law.step(t, measurement, reference)
            torque = self._guard(output.torque)
            self._send_commands(torque, CommandMode.TORQUE)
            error = [q - qd for q, qd in zip(measurement.position, reference.position)]
            if tracking:
                self.metrics.add(error, torque)
            worst = max(abs(e) for e in error)
            if worst > self.rig.safety.max_tracking_error:
                raise SafeStop(f"tracking error {worst:.3g} rad exceeds the safety bound "
                               f"{self.rig.safety.max_tracking_error:g} rad: controller diverging")
            self.cycles = cycle + 1
            self.observer.on_cycle(CycleRecord(cycle, t, tracking, measurement, reference, output, torque))
            if self.mode == "realtime":
                next_sync += self.period

    def _wait_until(self, when: float) -> float:
        delay = when - self.wall()
        if delay > 0:
            self.sleep(delay)
        elif -delay > self.period:
            self.counters["late_cycles"] += 1
        return when

    def _send_sync(self) -> None:
        self._sync_counter = self._sync_counter % 240 + 1
        self.port.send(self.protocol.sync(self._sync_counter))

    def _collect_feedback(self, cycle: int) -> Measurement:
        states = self._states
        for i in range(len(states)):
            states[i] = None
        timeout = self.rig.safety.feedback_timeout if self.mode == "lockstep" else self.period * 0.9
        deadline = self.wall() + timeout
        pending = len(states)
        while pending:
            remaining = deadline - self.wall()
            if remaining <= 0:
                missing = [str(n) for n, s in zip(self.node_ids, states) if s is None]
                if self.mode == "realtime" and cycle > 0:
                    self.counters["deadline_misses"] += 1
                    if self.counters["deadline_misses"] >= self.rig.safety.deadline_miss_limit:
                        raise SafeStop(f"no JointState from node(s) {', '.join(missing)}: "
                                       f"{self.counters['deadline_misses']} feedback deadlines missed")
                    break
                raise SafeStop(f"no JointState from node(s) {', '.join(missing)} within "
                               f"{timeout * 1e3:.0f} ms of SYNC (cycle {cycle})")
            frame = self.port.recv(remaining)
            if frame is None:
                continue
            state = self._dispatch(frame)
            if state is not None:
                index = self._index[state.node_id]
                if states[index] is None:
                    pending -= 1
                states[index] = state
        if any(s is None for s in states):   # realtime miss: hold the last measurement
            return self._last_measurement
        for state in states:
            if state.status & StatusBit.FAULT:
                raise SafeStop(f"node {state.node_id} reports a fault (status 0x{state.status:X})")
        self._check_heartbeats()
        measurement = Measurement(tuple(s.position for s in states), tuple(s.velocity for s in states),
                                  tuple(s.joint_torque for s in states))
        self._last_measurement = measurement
        return measurement

    def _guard(self, torque: tuple[float, ...]) -> tuple[float, ...]:
        out = []
        for value, module in zip(torque, self.rig.modules):
            if not math.isfinite(value):
                raise SafeStop(f"controller produced a non-finite torque for node {module.node_id}")
            limit = module.limits.torque
            if abs(value) > limit:
                self.counters["torque_saturated"] += 1
                value = math.copysign(limit, value)
            out.append(value)
        return tuple(out)

    def _send_commands(self, torque, mode: int) -> None:
        self._command_counter = (self._command_counter + 1) & 0xF
        for node_id, value in zip(self.node_ids, torque):
            self.port.send(self.protocol.command(node_id, value, mode, self._command_counter))
        self._last_torque = tuple(torque)

    # ---- receive side ------------------------------------------------------------------
    def _dispatch(self, frame: Frame) -> JointState | None:
        """Decode one frame, update liveness; returns a JointState, else None."""
        if frame.arbitration_id < 0:
            self.counters["bus_error_frames"] += 1
            return None
        try:
            message = self.protocol.decode(frame.arbitration_id, frame.data)
        except FrameError as exc:
            self.counters[exc.kind] += 1
            return None
        node_id = getattr(message, "node_id", None)
        if node_id is not None and node_id not in self._index:
            self.counters["unexpected_node"] += 1
            return None
        if isinstance(message, JointState):
            self._last_heard[node_id] = self.wall()
            return message
        if isinstance(message, Heartbeat):
            self._nmt_state[node_id] = message.state
            self._last_heard[node_id] = self.wall()
            if message.state == NmtState.BOOT_UP and self.cycles:
                raise SafeStop(f"node {node_id} rebooted during the run")
        elif isinstance(message, Emcy):
            if message.error_code != 0:
                raise SafeStop(f"node {node_id} EMCY 0x{message.error_code:04X} "
                               f"(fault code {message.fault_code}, detail {message.detail})")
        elif isinstance(message, JointStatus):
            self._status[node_id] = message
        else:
            self.counters["ignored"] += 1      # our own SYNC/NMT/commands echoed by some buses
        return None

    def _check_heartbeats(self) -> None:
        now = self.wall()
        limit = self.rig.safety.heartbeat_timeout
        lost = [n for n in self.node_ids if now - self._last_heard.get(n, now) > limit]
        if lost:
            raise SafeStop(f"node(s) {', '.join(map(str, lost))} lost: silent for more than {limit:g} s")

    def _check_stop(self) -> None:
        if self.stop_requested:
            raise SafeStop(f"stopped: {self.stop_requested}", EXIT_STOPPED)

    # ---- stopping ----------------------------------------------------------------------
    def _safe_stop(self, reason: str) -> None:
        """Zero torque to every node, then NMT stop. Best effort: a dead bus must not hang us."""
        try:
            self._send_commands(tuple(0.0 for _ in self.node_ids), CommandMode.IDLE)
            self.port.send(self.protocol.nmt(NmtCommand.STOP, 0))
        except Exception as exc:  # the bus may be the reason we are stopping
            self.counters["safe_stop_send_failed"] += 1
            self.observer.on_event("safe_stop_failed", f"could not send safe-stop frames: {exc}")
        self.observer.on_event("stop", reason)

    def _result(self, completed, reason, exit_code, started) -> RunResult:
        return RunResult(completed, reason, exit_code, self.cycles, self.metrics, dict(self.counters),
                         self.wall() - started)
