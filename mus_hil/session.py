"""The controller's run: start-up sequence, the cycle loop, and the one safe-stop path.

Start-up: every node's heartbeat; a few SYNCs to sample every node before enabling it (no latched
fault, same protocol version, inside its limits: mus_hil/node_checks.py); NMT start; every node
OPERATIONAL. Cycles: SYNC k, every node's JointState of cycle k, compute, commands.

Lockstep: the next SYNC goes out at once (simulated time advances one period per SYNC). Realtime:
SYNC k is due at wall time start + k·T, from the drift-free timer or the kernel's periodic task
(mus_hil/cycle_clock.py). A realtime cycle whose feedback misses its deadline holds the last
command (resent, fresh alive counter); skipped slots, feedback misses and commands sent after the
next SYNC are deadline misses; `safety.deadline_miss_limit` of them in a row stop the run safely.
A lockstep cycle waits for every node's answer until it arrives or is certain to be lost
(mus_hil/lockstep_answers.py: the lossy link reports what it lost), so a lockstep run is the
same on any machine and any transport; a cycle whose feedback was lost is held the same way and
counted; the limit in a row stops it too, as does the limit within twice as many cycles
(mus_hil/feedback.py decides what is usable). While it waits it watches liveness: every node
silent for `safety.heartbeat_timeout_s` is the bus gone quiet, some of them are lost nodes.
Every cycle is timed (mus_hil/timing.py). The loop knows nothing about python-can: it talks
through a Port.

A family without a broadcast trigger (`JointDrive.broadcast_trigger` False: each command frame
is answered by one sample from its node) runs the same loop: the commands sent at the end of a
cycle (or the held command of a missed one) are the next cycle's trigger
(mus_hil/cycle_triggers.py, ReplyTrigger); its nodes speak only when spoken to, so start-up
first sends the drive's passive query, and the preflight samples answer that query. Without
heartbeats (`JointDrive.heartbeats` False) a node's samples are its liveness, lost after the
drive's `liveness_timeout` of silence.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from mus_hil.control.base import ControlLaw, ControlOutput, Measurement
from mus_hil.cycle_clock import DriftFreeTimer
from mus_hil.cycle_receive import FrameReader
from mus_hil.cycle_triggers import LockstepTrigger, PeriodicTrigger, ReplyTrigger, TimerTrigger, is_stale_after
from mus_hil.drives.base import JointDrive
from mus_hil.drives.mus_joint import MusJointDrive
from mus_hil.errors import EXIT_FAILED, EXIT_STOPPED, BusError, ConfigError, SafeStop
from mus_hil.feedback import FeedbackGate
from mus_hil.lockstep_answers import LockstepAnswers
from mus_hil.metrics import TrackingMetrics
from mus_hil.miss_policy import MissPolicy
from mus_hil.node_supervisor import NodeSupervisor
from mus_hil.ports import Port
from mus_hil.protocol import CommandMode, Frame, JointState, NmtState, Protocol
from mus_hil.protocol.construct import fast_constructor
from mus_hil.realtime_setup import gc_paused
from mus_hil.rig import RigConfig
from mus_hil.timing import CycleTiming, TimingStats
from mus_hil.trajectory import Reference, RunReference, SineTrajectory

_MEASUREMENT = fast_constructor(Measurement)     # built every cycle (see protocol/construct.py)


@dataclass(slots=True)
class CycleRecord:
    """One control cycle as the controller saw it (for recorders and experiments)."""

    cycle: int
    time: float
    tracking: bool
    measurement: Measurement
    reference: Reference
    output: ControlOutput
    torque: tuple[float, ...]          # as sent, after saturation
    timing: CycleTiming | None = None  # this cycle's time stamps (session clock)


_RECORD = fast_constructor(CycleRecord)          # every field given, once per cycle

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
    timing: dict[str, object] = field(default_factory=dict)
    digest: str = ""                  # determinism digest of every cycle (mus_hil/run_digest.py)
    torque_steps: tuple[float, ...] | None = None   # the drive's torque resolution (motor side), if coarse




class ControllerSession:
    """One run of the controller against a rig's nodes: start-up, the cycle loop, the one
    safe-stop path. Protocol-specific work is the drive's (mus_hil/drives/), receiving the
    reader's (mus_hil/cycle_receive.py), starting a cycle the trigger's
    (mus_hil/cycle_triggers.py), the nodes' health the supervisor's, misses the miss policy's."""

    def __init__(self, port: Port, protocol: Protocol | None, rig: RigConfig, law: ControlLaw, *,
                 mode: str = "lockstep", duration: float = 10.0,
                 observer: SessionObserver | None = None, drive: JointDrive | None = None,
                 wall_clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 epoch_clock: Callable[[], float] = time.time) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        if drive is None:           # the default family
            drive = MusJointDrive(protocol, rig.node_ids)
        self.port = port
        self.drive = drive
        self.rig = rig
        self.law = law
        self.mode = mode
        self.duration = duration
        self.observer = observer or SessionObserver()
        self.wall = wall_clock
        self.node_ids = rig.node_ids
        self.period = rig.cycle_period
        self.counters: Counter[str] = Counter()
        self.metrics = TrackingMetrics(len(self.node_ids))
        self.timing = TimingStats(self.period, rig.safety.deadline_miss_limit)
        self.stop_requested: str | None = None     # set from a signal handler
        self.bus_name = getattr(port, "name", "the bus")
        # The nodes' liveness on their own time: simulated time on the in-memory link (a run
        # stalled on a loaded machine is not a silent node there), the wall clock on a bus.
        node_clock = getattr(port, "link_clock", None) or wall_clock
        self.liveness_timeout = drive.liveness_timeout or rig.safety.heartbeat_timeout
        if mode == "lockstep" and node_clock is wall_clock:
            # Lockstep on a bus: simulated nodes answer as fast as this machine runs them, so a wall
            # bound tighter than the rig's heartbeat timeout would judge the machine, not the nodes.
            self.liveness_timeout = max(self.liveness_timeout, rig.safety.heartbeat_timeout)
        self.supervisor = NodeSupervisor(self.node_ids, node_clock, self.liveness_timeout,
                                         self.bus_name, self.counters)
        self._feedback = FeedbackGate(self.node_ids, [m.limits for m in rig.modules], self.period)
        self._answers = LockstepAnswers(self.node_ids, drive.answer_rule(), drive.answer_tag)
        self.reader = FrameReader(port, drive, self.supervisor, self._feedback, self._answers, self.counters,
                                  wall_clock, lambda kind, message: self.observer.on_event(kind, message))
        self.reader.watch_gaps = mode == "lockstep"
        self._tracks_sent = self.reader.tracks_sent
        self.reader.excuse_stalls = node_clock is wall_clock
        self.misses = MissPolicy(rig.safety.deadline_miss_limit, in_a_row_stops=mode == "lockstep")
        self._lockstep = mode == "lockstep"
        self._feedback_timeout = rig.safety.feedback_timeout
        self._answer_tag = drive.answer_tag
        self._torque_limits = tuple(m.limits.torque for m in rig.modules)
        self._replies = not drive.broadcast_trigger     # the commands trigger the cycle
        self._enabled = False                   # enable frames sent: a prompt is a (held) command
        self.sync_source = self._choose_sync_source()
        self.trigger = self._make_trigger(sleep, epoch_clock)
        self._last_torque = tuple(0.0 for _ in self.node_ids)
        self._commanded = False                 # no command sent yet: nothing to hold
        self.last_error: tuple[float, ...] = tuple(0.0 for _ in self.node_ids)
        self.cycles = 0

    def _choose_sync_source(self) -> str:
        if self.mode == "lockstep":
            return "lockstep"
        choice = self.rig.realtime.sync
        if not self.drive.broadcast_trigger:
            if choice == "periodic":
                raise ConfigError(f"[realtime] sync = \"periodic\": the {self.drive.family} family has no "
                                  "broadcast trigger to send periodically (its commands trigger the cycle)")
            return "timer"
        if not self.drive.periodic_trigger:
            if choice == "periodic":
                raise ConfigError(f"[realtime] sync = \"periodic\": the {self.drive.family} family's cycle is a "
                                  "round of requests, not one trigger frame; use \"timer\" or \"auto\"")
            return "timer"
        can_periodic = callable(getattr(self.port, "start_periodic", None))
        if choice == "auto":
            return "periodic" if can_periodic and getattr(self.port, "periodic_in_kernel", False) else "timer"
        if choice == "periodic" and not can_periodic:
            raise ConfigError("[realtime] sync = \"periodic\" needs a python-can bus (send_periodic); "
                              "this port has none")
        return choice

    def _make_trigger(self, sleep, epoch_clock):
        if self._replies:
            timer = None if self.sync_source == "lockstep" else \
                DriftFreeTimer(self.period, self.wall, sleep, spin=self.rig.realtime.spin)
            return ReplyTrigger(self._prompt, self.wall, self._answers, self.drive.trigger_counter_max,
                                timer, epoch_clock)
        if self.sync_source == "lockstep":
            return LockstepTrigger(self._send, self.drive, self.wall, self._answers)
        if self.sync_source == "periodic":
            self.reader.periodic_trigger = True       # the task's triggers come back: not a forger
            return PeriodicTrigger(self.port, self.drive, self.reader, self.period, self.wall, epoch_clock,
                                   self.counters)
        timer = DriftFreeTimer(self.period, self.wall, sleep, spin=self.rig.realtime.spin)
        timer.before_due = self.reader.act_on_waiting
        return TimerTrigger(self._send, self.drive, self.wall, timer, epoch_clock)

    # ---- public ------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Start up, track, stop safely. Never leaves the nodes enabled."""
        started = self.wall()
        try:
            self._start_up()
            with gc_paused(self.rig.realtime.gc if self.mode == "realtime" else "off"):
                self._cycle_loop()
        except SafeStop as stop:
            self._safe_stop(stop.reason)
            return self._result(False, stop.reason, stop.exit_code, started)
        except BusError as exc:          # bus-off, a send refused, the connection lost
            stop = SafeStop(f"bus error: {exc}")
            self._safe_stop(stop.reason)
            return self._result(False, stop.reason, stop.exit_code, started)
        except BaseException:
            self._safe_stop("internal error")
            raise
        self._safe_stop("run complete")
        return self._finished(started)

    def request_stop(self, reason: str) -> None:
        self.stop_requested = reason

    # ---- start-up ----------------------------------------------------------------------
    def _start_up(self) -> None:
        timeout = self.rig.safety.startup_timeout
        nodes = self.supervisor
        if self._replies:       # its nodes speak only when spoken to
            self._send_batch(self.drive.query(), trigger=False)
        heard_from = "reply" if self._replies else "heartbeat"
        self.reader.wait_for(lambda: not nodes.missing(), timeout,
                             lambda: f"no {heard_from} from node(s) {self._names(nodes.missing())} "
                             f"within {timeout:g} s",
                             self._check_stop)
        self.reader.keep_back(self.drive.configure(self.port))    # e.g. CANopen SDO; never enables
        self.trigger.start()
        self._preflight(timeout)
        self.observer.on_event("start", f"nodes {list(self.node_ids)} present and healthy; {self.drive.enable_name}")
        on_wire = [self._send(frame) for frame in self.drive.enable()]
        self._enabled = True
        if any(copies != [] for copies in on_wire):
            self._answers.reset()        # the nodes restart their trigger sequence when enabled
        self.reader.wait_for(lambda: not nodes.missing(NmtState.OPERATIONAL), timeout,
                             lambda: f"node(s) {self._names(nodes.missing(NmtState.OPERATIONAL))} did not "
                             f"enter OPERATIONAL within {timeout:g} s", self._check_stop)
        nodes.running = True

    @staticmethod
    def _names(nodes) -> str:
        return ", ".join(map(str, nodes))

    def _preflight(self, timeout: float) -> None:
        """Trigger until every node has answered with a sample and a report, then check them all
        before any node is enabled (a faulted or foreign node must never be enabled)."""
        deadline = self.wall() + timeout
        latest: dict[int, JointState] = {}
        reports = self.supervisor.reports
        self.trigger.begin_phase()
        needs_report = self.drive.sends_reports
        while not all(n in latest and (n in reports or not needs_report) for n in self.node_ids):
            self._check_stop()
            if self.wall() > deadline:
                break
            timing = self.trigger.begin_cycle()
            if self.mode == "lockstep":
                self._gather_lockstep(timing, deadline)
                latest.update((s.node_id, s) for s in self._feedback.states if s is not None)
            else:       # sampling before enabling is not on the clock: a late answer still counts
                self._gather_realtime(min(deadline, self.wall() + max(0.1, 2 * self.period)))
                latest.update(self.reader.latest)
        problems = [p for m in self.rig.modules
                    for p in self.drive.problems(m, latest.get(m.node_id), reports.get(m.node_id))]
        if problems:
            raise SafeStop("start-up check failed: " + "; ".join(problems))

    # ---- cycles ------------------------------------------------------------------------
    def _cycle_loop(self) -> None:
        reference_of: RunReference | None = None
        approach = self.rig.trajectory.approach_s
        total = round((approach + self.duration) / self.period)
        limit = self.rig.safety.max_tracking_error
        period = self.period
        wall = self.wall
        begin_cycle = self.trigger.begin_cycle
        collect = self._collect_feedback
        step = self.law.step
        applied = self.drive.applied
        guard = self._guard
        send_commands = self._send_commands
        finish = self._finish_cycle
        add_metrics = self.metrics.add
        on_cycle = self.observer.on_cycle
        torque_mode = CommandMode.TORQUE
        self.trigger.begin_phase()
        while True:
            if self.stop_requested:
                self._check_stop()
            timing = begin_cycle()
            cycle = timing.cycle
            if cycle > total:
                # The run's last slots passed without a cycle (a stall): they are misses too.
                self.timing.skip(max(0, min(timing.skipped, total - (cycle - timing.skipped) + 1)))
                if self.timing.cycles == 0 and self.mode == "realtime":
                    raise SafeStop(f"no cycle ran: all {self.timing.skipped} slots of the run passed while "
                                   "this process was held up")
                break
            measurement = collect(timing)
            if measurement is None:         # feedback miss: hold the last command
                if self._commanded:
                    send_commands(self._last_torque, torque_mode)
                timing.command = wall()
                finish(timing)
                continue
            t = cycle * period
            if reference_of is None:
                reference_of = RunReference(SineTrajectory(self.rig.trajectory), measurement.position, approach)
            reference, tracking = reference_of(t)
            output = step(t, measurement, reference)
            torque = applied(guard(output.torque))
            timing.computed = wall()
            send_commands(torque, torque_mode)
            timing.command = wall()
            error = tuple([q - qd for q, qd in zip(measurement.position, reference.position)])
            self.last_error = error
            if tracking:
                add_metrics(error, torque)
            worst = max(map(abs, error))
            if worst > limit:
                raise SafeStop(f"tracking error {worst:.3g} rad exceeds the safety bound "
                               f"{limit:g} rad: controller diverging")
            finish(timing)
            on_cycle(_RECORD(cycle, t, tracking, measurement, reference, output, torque, timing))

    def _gather_lockstep(self, timing: CycleTiming, limit: float | None = None) -> bool:
        fallback = timing.sync + self._feedback_timeout
        return self.reader.gather_lockstep(self._answer_tag(self.trigger.counter),
                                           fallback if limit is None else min(fallback, limit))

    def _gather_realtime(self, deadline: float) -> bool:
        epoch = self.trigger.epoch
        return self.reader.gather_realtime(self.drive.answer_tag(self.trigger.counter), deadline,
                                           lambda frame: is_stale_after(epoch, frame),
                                           periodic=self.sync_source == "periodic")

    def _collect_feedback(self, timing: CycleTiming) -> Measurement | None:
        """This cycle's measurement; None when the cycle missed its feedback (the caller holds)."""
        if self._lockstep:
            self._gather_lockstep(timing)
        else:
            self._gather_realtime(timing.sync + self.period * self.rig.realtime.feedback_deadline)
        gate = self._feedback
        states = gate.finish()
        if gate.any_faulted:
            faulted = gate.faulted()
            if faulted:
                raise SafeStop(f"node(s) {self._names(faulted)} report a fault in their JointState status")
        supervisor = self.supervisor
        if not self.reader.stalled:     # else judged next cycle, once the nodes had time to answer
            supervisor.check_liveness()
        supervisor.confirm_left_operational(gate.states, self._commanded)
        if states is None:
            timing.miss = "feedback"
            self.counters["feedback_misses"] += 1
            missing = gate.missing()
            reason = self.misses.miss(missing, self.counters)
            if reason:
                raise SafeStop(reason)
            self.observer.on_event("feedback_miss", f"cycle {timing.cycle}: no usable JointState from "
                                   f"node(s) {self._names(missing)}")
            return None
        self.misses.hit()
        timing.feedback = self.reader.feedback_time
        return _MEASUREMENT(tuple([s.position for s in states]), tuple([s.velocity for s in states]),
                            tuple([s.joint_torque for s in states]))

    def _finish_cycle(self, timing: CycleTiming) -> None:
        """Account the cycle; too many deadline misses in a row stop the run."""
        if self.mode == "realtime" and not timing.miss:
            slot_start = timing.due if timing.due == timing.due else timing.sync
            if timing.command > slot_start + self.period:
                timing.miss = "overrun"
        run = self.timing.record(timing)
        self.cycles = self.timing.cycles
        if self.mode == "realtime" and run >= self.timing.miss_limit:
            silent = self.supervisor.silent_for(0.8 * run * self.period)    # quiet through the misses
            raise SafeStop(f"{run} cycle deadlines missed in a row (limit {self.timing.miss_limit}; "
                           f"last: {timing.miss or 'controller woke up late'})"
                           + (f": no frame from node(s) {self._names(silent)} meanwhile" if silent else ""))

    def _guard(self, torque: tuple[float, ...]) -> tuple[float, ...]:
        out = []
        for i, (value, limit) in enumerate(zip(torque, self._torque_limits)):
            if not -limit <= value <= limit:      # beyond the limit, or not a number
                if not math.isfinite(value):
                    raise SafeStop(f"controller produced a non-finite torque for node {self.node_ids[i]}")
                self.counters["torque_saturated"] += 1
                value = math.copysign(limit, value)
            out.append(value)
        return tuple(out)

    def _send(self, frame):
        if self._tracks_sent:
            self.reader.sent(frame)
        return self.port.send(frame)

    def _send_commands(self, torque, mode: CommandMode) -> None:
        if self._replies:
            self._send_batch(self.drive.commands(torque, mode))
        else:
            send = self.port.send           # self._send, inline (once per frame)
            if self._tracks_sent:
                sent = self.reader.sent
                for frame in self.drive.commands(torque, mode):
                    sent(frame)
                    send(frame)
            else:
                for frame in self.drive.commands(torque, mode):
                    send(frame)
        self._last_torque = tuple(torque)
        self._commanded = True

    def _send_batch(self, frames: list[Frame], *, trigger: bool = True) -> None:
        """One frame per node, in node order, each answered by one sample: with `trigger`, the
        next cycle's trigger (the nodes it reached will answer)."""
        reached = []
        for node_id, frame in zip(self.node_ids, frames):
            on_wire = self._send(frame)
            if on_wire is None or on_wire:
                reached.append(node_id)
        if trigger:
            self.trigger.sent(reached)

    def _prompt(self) -> None:
        """A cycle nothing was sent for yet: before the nodes are enabled the passive query,
        after it the held command (zero before the first)."""
        if self._enabled:
            self._send_commands(self._last_torque, CommandMode.TORQUE)
        else:
            self._send_batch(self.drive.query())

    def _check_stop(self) -> None:
        if self.stop_requested:
            raise SafeStop(f"stopped: {self.stop_requested}", EXIT_STOPPED)

    # ---- stopping ----------------------------------------------------------------------
    def _safe_stop(self, reason: str) -> None:
        """Trigger off, zero torque to every node, then disable them: the last frames we send.
        Best effort: a dead bus must not hang us."""
        self.supervisor.running = False
        try:
            self.trigger.stop()
            self._send_commands(tuple(0.0 for _ in self.node_ids), CommandMode.IDLE)
            for frame in self.drive.disable():
                self._send(frame)
        except Exception as exc:  # the bus may be the reason we are stopping
            self.counters["safe_stop_send_failed"] += 1
            self.observer.on_event("safe_stop_failed", f"could not send safe-stop frames: {exc}")
        self.observer.on_event("stop", reason)

    def _finished(self, started: float) -> RunResult:
        """A run that went the distance: exit 0 unless realtime deadline misses exceed the tolerance."""
        tolerance = self.rig.realtime.miss_tolerance
        fraction = self.timing.miss_fraction()
        if self.mode == "realtime" and fraction > tolerance:
            return self._result(True, f"deadline misses in {fraction:.2%} of cycles exceed the tolerance "
                                f"{tolerance:.2%} ({self.timing.deadline_misses} of "
                                f"{self.timing.cycles + self.timing.skipped})", EXIT_FAILED, started)
        return self._result(True, "run complete", 0, started)

    def _trigger_name(self) -> str:
        """What starts a cycle on this drive family's bus, for the timing lines (without a
        broadcast trigger: the command frame that prompts each node's reply)."""
        if self._replies:
            return "prompt"
        return "SYNC" if self.drive.periodic_trigger else "requests"

    def _result(self, completed, reason, exit_code, started) -> RunResult:
        timing = {"mode": self.mode, "sync_source": self.sync_source, "trigger": self._trigger_name(),
                  **self.timing.as_dict(),
                  "miss_tolerance": self.rig.realtime.miss_tolerance if self.mode == "realtime" else None}
        return RunResult(completed, reason, exit_code, self.cycles, self.metrics, dict(self.counters),
                         self.wall() - started, timing, torque_steps=self.drive.torque_steps())
