"""The controller's receive side: every frame read, interpreted by the drive and handed to the
node supervisor; a cycle's samples gathered (lockstep: until every answer has arrived or is
certain to be lost; realtime: until the feedback deadline); the periodic trigger read.

One reader owns the port's receive direction, so frames read ahead (a SYNC backlog drained)
come back in order. Nothing here sends.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable

from mus_hil.drives.base import PART_OF_SAMPLE, JointDrive, NodeAlive, NodeFault, NodeReport
from mus_hil.errors import FrameError, SafeStop
from mus_hil.feedback import FeedbackGate
from mus_hil.link_notice import LINK_NOTICE_ID, lost_frame
from mus_hil.lockstep_answers import LockstepAnswers, Verdict
from mus_hil.node_supervisor import NodeSupervisor
from mus_hil.ports import Port
from mus_hil.protocol import Frame, JointState, NmtState, StatusBit

# How many of its own frames the controller remembers to recognise their echo (a bus that loops
# own frames back returns them within a few cycles; 2 nodes send ~4 frames a cycle) -- assumption.
OWN_ECHO_WINDOW = 512
# Lockstep: how often a cycle waiting for its answers looks at the nodes' liveness.
LIVENESS_POLL_S = 0.05
# A receive that returns this much later than asked means this process was stalled -- assumption
# (scheduling noise on the reference machine is well below 1 ms, stalls under load tens of ms).
STALL_S = 0.01


class FrameReader:
    def __init__(self, port: Port, drive: JointDrive, supervisor: NodeSupervisor, gate: FeedbackGate,
                 answers: LockstepAnswers, counters: Counter[str], wall: Callable[[], float],
                 on_event: Callable[[str, str], None]) -> None:
        self.port = port
        self.drive = drive
        self.supervisor = supervisor
        self.gate = gate
        self.answers = answers
        self.counters = counters
        self.wall = wall
        self.on_event = on_event
        self.synchronous = bool(getattr(port, "synchronous", False))
        # A port that never echoes: any frame on the controller's ids is another sender's, and
        # the own frames need not be remembered (`sent` is then never called: see `tracks_sent`).
        self.tracks_sent = bool(getattr(port, "echoes", True))
        self.stalled = False                    # the last gather was stalled (not the nodes' fault)
        self.watch_gaps = False                 # lockstep: a gap between two reads is a stall too
        self.excuse_stalls = True               # the nodes' liveness is on the wall clock
        self.periodic_trigger = False           # a periodic task sends the triggers from this bus
        self._returned: float | None = None     # when the last read returned
        self.feedback_time = float("nan")
        self.stall_time = 0.0                   # seconds of own stalls seen so far
        self._index = {n: i for i, n in enumerate(drive.node_ids)}
        self._samples_alive = not drive.heartbeats     # a sample is the node's liveness and state
        self._dedupes = drive.dedupes_samples          # the drive drops a link's duplicated samples itself
        self._sample_decoders = drive.sample_decoders()
        self._backlog: deque[Frame] = deque()
        self.latest: dict[int, JointState] = {}  # each node's newest sample, whichever cycle it answers
        self._sent: dict[tuple[int, bytes], int] = {}          # own frames a bus may echo back
        self._sent_order: deque[tuple[int, bytes]] = deque()

    # ---- own frames ----------------------------------------------------------------------------
    def sent(self, frame: Frame) -> None:
        """The controller sent this frame: a bus that echoes own frames may bring it back."""
        key = (frame[0], frame[1])
        sent = self._sent
        sent[key] = sent.get(key, 0) + 1      # a plain dict: Counter's __missing__ is a call per new key
        order = self._sent_order
        order.append(key)
        if len(order) > OWN_ECHO_WINDOW:
            old = order.popleft()
            left = sent.get(old, 0) - 1     # echoes seen took the count down already: never below 0
            if left > 0:
                sent[old] = left
            else:
                sent.pop(old, None)

    def _on_controller_id(self, frame: Frame) -> None:
        """A frame on an id only the controller sends: its own echo, else another sender --
        like CANopen's duplicate-node detection, a safe stop naming the id."""
        if self.periodic_trigger and self.drive.trigger_counter(frame) is not None:
            self.counters["own_echo"] += 1
            return
        key = (frame.arbitration_id, frame.data)
        if self._sent.get(key):
            self._sent[key] -= 1        # stays in the window (count 0) until it leaves it
            self.counters["own_echo"] += 1
            return
        raise SafeStop(f"another sender on 0x{frame.arbitration_id:03X}, an id only this controller "
                       f"transmits on (frame {frame.data.hex() or 'empty'} was not sent by it): "
                       "a second controller or a forger on the bus")

    # ---- frames --------------------------------------------------------------------------------
    def next_frame(self, timeout: float) -> Frame | None:
        """The next received frame: those kept back (read ahead) come first. A read that returns
        much later than asked, or (lockstep, where nothing sleeps between reads) a read asked for
        much later than the previous one returned, means this process was not running (the
        machine, or an emulator, stalled it): that time is excused, nobody's silence."""
        if self._backlog:
            return self._backlog.popleft()
        if not self.excuse_stalls:      # the nodes live on simulated time: a stall is nothing to them
            return self.port.recv(timeout)
        wall = self.wall
        asked = wall()
        if self.watch_gaps and self._returned is not None and asked - self._returned > STALL_S:
            self._stall(asked - self._returned)
        frame = self.port.recv(timeout)
        self._returned = returned = wall()
        overslept = returned - asked - (timeout or 0.0)
        if overslept > STALL_S:
            self._stall(overslept)
        return frame

    def _stall(self, seconds: float) -> None:
        if not self.excuse_stalls:     # the nodes live on simulated time: a wall stall is nothing to them
            return
        self.stalled = True
        self.stall_time += seconds
        self.supervisor.excuse(seconds)
        self.counters["own_stalls"] += 1

    def keep_back(self, frames: list[Frame], *, first: bool = False) -> None:
        if first:
            self._backlog.extendleft(reversed(frames))
        else:
            self._backlog.extend(frames)

    def dispatch(self, frame: Frame) -> JointState | None:
        """Interpret one frame and act on it (liveness, state, fault, report); returns a sample."""
        arbitration_id = frame[0]
        decode = self._sample_decoders.get(arbitration_id)
        if decode is not None:          # a whole sample: straight to its decoder (as interpret would)
            try:
                event = decode(frame[1])
            except FrameError as exc:
                self.counters[exc.kind] += 1
                return None
        else:
            if arbitration_id < 0:
                self.counters["link_lost_frames" if arbitration_id == LINK_NOTICE_ID
                              else "bus_error_frames"] += 1
                return None
            if self.drive.transmits(arbitration_id):
                self._on_controller_id(frame)
                return None
            try:
                event = self.drive.interpret(frame)
            except FrameError as exc:
                self.counters[exc.kind] += 1
                return None
        if type(event) is JointState:
            node_id = event.node_id
            if node_id not in self._index:
                self.counters["unexpected_node"] += 1
                return None
            if self._samples_alive:
                self.supervisor.alive(node_id, NmtState.OPERATIONAL
                                      if event.status & StatusBit.TORQUE_ENABLED else NmtState.PRE_OPERATIONAL)
            else:
                self.supervisor.heard(node_id)
            self.latest[node_id] = event
            return event
        node_id = getattr(event, "node_id", None)
        if node_id is not None and node_id not in self._index:
            self.counters["unexpected_node"] += 1
        elif isinstance(event, NodeAlive):
            self.supervisor.alive(node_id, event.state)
        elif isinstance(event, NodeFault):
            raise SafeStop(f"node {node_id} {event.description}")
        elif isinstance(event, NodeReport):
            self.supervisor.reports[node_id] = event.report
        elif event is not PART_OF_SAMPLE:
            self.counters["ignored"] += 1      # our own frames echoed by some buses, and the like
        return None

    def act_on_waiting(self) -> None:
        """Between two cycles: act on the frames already received up to the first of a node's
        samples (status reports, heartbeats, EMCY), so that the next trigger's window holds its
        answers and not these. The order is kept: a sample, a link notice and whatever follows
        them wait for the gather. A fault among them stops the run here, before the trigger."""
        if self._backlog:
            return
        recv, answer_node = self.port.recv, self.drive.answer_node
        while True:
            frame = recv(0.0)
            if frame is None:
                return
            if frame[0] < 0 or answer_node(frame) is not None:
                self._backlog.append(frame)
                return
            self.dispatch(frame)

    def wait_for(self, done: Callable[[], bool], timeout: float, message: Callable[[], str],
                 check_stop: Callable[[], None]) -> None:
        """Read and act on frames until `done()`; SafeStop(message()) after `timeout`."""
        deadline = self.wall() + timeout
        while not done():
            check_stop()
            remaining = deadline - self.wall()
            if remaining <= 0:
                raise SafeStop(message())
            frame = self.next_frame(min(remaining, 0.05))
            if frame is not None:
                self.dispatch(frame)

    # ---- a cycle's samples ---------------------------------------------------------------------
    def gather_lockstep(self, expected_tag: int, fallback: float) -> bool:
        """Fill the gate with this trigger's answers until every node's answer has arrived or is
        certain to be lost; True when all are usable. `fallback` (wall time) bounds only a loss
        the link cannot report (faults injected outside this process); own stalls extend it.
        Liveness is checked while waiting."""
        gate, answers = self.gate, self.answers
        gate.begin(expected_tag)
        self.stalled = False
        wall = self.wall
        started = wall()
        synchronous = self.synchronous
        no_wait = synchronous and not self.excuse_stalls     # everything is there already, no stall to judge
        while gate.pending and not answers.complete:
            wait = 0.0 if no_wait else min(LIVENESS_POLL_S, max(0.0, fallback - wall()))
            stalls_before = self.stall_time
            frame = self.next_frame(wait)
            stalled = self.stall_time - stalls_before
            fallback += stalled          # an own stall: nothing lost meanwhile either
            if frame is None:
                if synchronous:
                    break              # a synchronous link: nothing more will come
                if not stalled:
                    self.supervisor.check_liveness()
                if self.wall() >= fallback:
                    self.counters["feedback_timeout"] += 1
                    self.on_event("feedback_timeout", f"no answer from node(s) "
                                  f"{', '.join(map(str, answers.missing()))} within "
                                  f"{self.wall() - started:.2f} s, none reported lost")
                    break
                continue
            if frame.arbitration_id == LINK_NOTICE_ID:
                self._on_link_notice(frame)
                continue
            state = self.dispatch(frame)
            if state is None:
                continue
            verdict = answers.offer(state.node_id, state.counter, None if self._dedupes else frame.data)
            if verdict is not Verdict.ANSWER:
                self.counters["duplicate_state" if verdict is Verdict.REPEAT else "stale_state"] += 1
                continue
            refused = gate.offer(state)
            if refused:
                self.counters[refused] += 1
        self.feedback_time = wall()
        return not gate.pending

    def _on_link_notice(self, notice: Frame) -> None:
        """The link dropped a received frame: a node's answer to this trigger is then lost."""
        self.counters["link_lost_frames"] += 1
        node_id = self.drive.answer_node(lost_frame(notice))
        if node_id is not None and node_id in self._index:
            self.answers.lost(node_id)

    def gather_realtime(self, expected_tag: int, deadline: float, is_stale: Callable[[Frame], bool],
                        periodic: bool) -> bool:
        """Fill the gate with this cycle's usable samples until `deadline`; True when all came.
        Before giving up it takes what already arrived (a stall of this process alone costs
        nothing). With a periodic trigger, the next trigger ends the wait (it is kept back)."""
        gate = self.gate
        gate.begin(expected_tag)
        self.stalled = False
        trigger_counter = self.drive.trigger_counter
        while gate.pending:
            remaining = deadline - self.wall()
            frame = self.next_frame(remaining if remaining > 0 else 0.0)
            if frame is None:
                if self.synchronous or remaining <= 0:
                    return False
                continue
            if periodic and trigger_counter(frame) is not None:
                self.keep_back([frame], first=True)     # the next cycle began before this one's feedback
                return False
            state = self.dispatch(frame)
            if state is not None:
                if is_stale(frame):
                    self.counters["stale_feedback"] += 1   # answers an earlier trigger: arrived late
                    continue
                refused = gate.offer(state)
                if refused:
                    self.counters[refused] += 1
        self.feedback_time = self.wall()
        return True
