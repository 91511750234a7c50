"""The simulated arm: every joint module's firmware on top of one coupled plant.

Reacts to frames and to time given by its runner (bus thread, or the in-memory direct link);
no I/O here. Cycle semantics (README, "Cycle semantics"): at SYNC k the plant is first
integrated from t_(k-1) to t_k under the commands held since the previous SYNC (zero-order
hold), then every module samples its sensors and sends JointState for t_k. In lockstep the
interval is one cycle period per SYNC counter step (a lost SYNC is made up at the next one). In
realtime the plant follows the wall clock as a real arm would: before any controller frame is
acted on (SYNC, command, NMT) it is integrated up to the frame's time on the bus (the runner
passes it) under the torque applied until then, so the sample is the state at
the SYNC, a command takes effect when it reached the bus, and a late controller leaves the arm
under its last command for as long as it is late (and, silent for longer than a period, the
plant is integrated while idle, so the command watchdog trips on time). Encoder velocity is over
the time actually elapsed between samples. JointState's counter is the low 4 bits of the SYNC
counter it answers, so the controller can tell a late answer to an earlier SYNC from the one it
waits for.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np

from firmware_sim.arm_plant import MIN_STEP_S, ArmPlant
from firmware_sim.controller_silence import ControllerSilence
from firmware_sim.faults import Fault
from firmware_sim.module import JointModule
from firmware_sim.module_objects import SDO_REQUEST, ModuleObjects
from mus_hil.errors import CrcError, DlcError, FrameError
from mus_hil.protocol import Emcy, Frame, JointCommand, JointStatus, Nmt, NmtState, Protocol, Sync
from mus_hil.protocol.definition import PROTOCOL_VERSION
from mus_hil.protocol.messages import REMOTE_FLAG
from mus_hil.protocol.sync_window import SYNC_COUNTER_MAX, SyncTracker
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides

# Saturation of the JointState signals (a real encoder/ADC saturates; strict encoding would not).
_POSITION_RANGE = 83.88
_VELOCITY_RANGE = 32.76
_TORQUE_RANGE = 32.76


_FROM_CONTROLLER = (Sync, JointCommand, Nmt)


def _clamp(value: float, limit: float) -> float:
    """min(max(value, -limit), limit), by comparison (NaN passes through alike)."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


class ArmSimulator:
    """Joint-module firmware for every node of a rig, sharing one plant."""

    def __init__(self, rig: RigConfig, protocol: Protocol, *, mode: str = "lockstep",
                 overrides: SimOverrides = SimOverrides()) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        self.rig = rig
        self.protocol = protocol
        self.mode = mode
        self._realtime = mode == "realtime"
        # Realtime: the SYNC's answer is the synchronous PDOs alone; the tick and the periodic
        # status wait until the controller has had them (see `_take_after_answer`).
        self.tick_waits_for_answer = self._realtime
        self._status_held_since: float | None = None    # the SYNC whose status waits (realtime)
        self._commands_awaited = 0          # the commands still to come before it goes
        self._answered_at = 0.0             # when the last SYNC was answered (its event time)
        self.overrides = overrides
        self.period = rig.cycle_period
        self._command_delay = overrides.command_delay_s if mode == "lockstep" else 0.0
        self._held: tuple[list[float], list[bool]] | None = None     # the previous period's command
        self.physics = ArmPlant(rig, overrides)
        self.plant = self.physics.plant
        self.modules = {m.node_id: JointModule(m.node_id, m.limits, rig.firmware) for m in rig.modules}
        self._order = [m.node_id for m in rig.modules]
        self._modules = [self.modules[n] for n in self._order]     # in node order, for the per-cycle loops
        self.encoders = self.physics.encoders
        self.torque_sensors = self.physics.torque_sensors
        self.cycles = 0
        self._status_every = max(1, round(rig.firmware.status_period / self.period))
        self._last_sample_time: float | None = None
        self._last_heartbeat: float | None = None
        self._sync = SyncTracker()
        self._sync_counter = 0
        self.counters: Counter[str] = Counter()
        self.silence = ControllerSilence(mode, self.period, rig.firmware.idle_watchdog, self.counters)
        self.on_emcy: Callable[[Emcy], None] | None = None   # e.g. the CLI's fault log
        self.on_foreign: Callable[[Frame], None] | None = None   # another sender on a module's ids
        self._sync_id = protocol.sync(1).arbitration_id
        self._quiet_until: dict[int, float] = {}      # a reset module's first heartbeat waits until then
        self._sdo_ids = {SDO_REQUEST + n: i for i, n in enumerate(self._order)}
        self._sdo_servers: dict[int, ModuleObjects] = {}          # made on a module's first SDO request

    # ---- lifecycle -----------------------------------------------------------------------
    def boot(self, now: float) -> list[Frame]:
        """Power-up: every module sends its boot-up message and enters PRE-OPERATIONAL."""
        self._last_heartbeat = now
        self.physics.start_wall_clock(now)
        return [self.protocol.heartbeat(n, NmtState.BOOT_UP) for n in self._order]

    # ---- frames ----------------------------------------------------------------------------
    def handle(self, frame: Frame, now: float) -> list[Frame]:
        """React to one received frame; returns the frames to send in response."""
        if frame.arbitration_id < 0:
            return []
        if frame.arbitration_id & REMOTE_FLAG:      # a remote request: the modules answer none
            self.counters["remote_frames"] += 1
            return []
        try:
            message = self.protocol.decode(frame.arbitration_id, frame.data)
        except (CrcError, DlcError) as exc:
            if frame.arbitration_id == self._sync_id and not frame.data:   # SYNC without its counter (CiA 301)
                return self._on_counterless_sync(now)
            return self._bad_command_frame(frame, exc)
        except FrameError as exc:
            if frame.arbitration_id in self._sdo_ids:    # an SDO request (CiA 301): the object dictionary
                return self._on_sdo(self._server(frame.arbitration_id), frame.data)
            self.counters[exc.kind] += 1
            return []
        kind = type(message)            # the decoder's own classes (faster than isinstance, per frame)
        if self._realtime and kind in _FROM_CONTROLLER:
            self._integrate_to_wall(now)
        if kind is Sync:
            self.silence.heard(now)
            self._answered_at = now
            return self._on_sync(message.counter)
        if kind is JointCommand:
            self.silence.heard(now)
            emcys = self.modules[message.node_id].on_command(message, self.sim_time)
            out = self._emcy_frames(emcys) if emcys else []
            self._commands_awaited -= 1
            if self._status_held_since is not None and self._commands_awaited <= 0:
                out += self._take_after_answer()
            return out
        if kind is Nmt:
            self.silence.heard(now)
            return self._on_nmt(message, now)
        node_id = getattr(message, "node_id", None)
        if node_id in self.modules:
            # A module's own id (its JointState, heartbeat, EMCY, status) that this simulator did not
            # send: a second node with the same id on the bus (CANopen's duplicate-node case).
            self.counters["foreign_sender"] += 1
            if self.on_foreign is not None:
                self.on_foreign(frame)
            return []
        self.counters["ignored"] += 1     # frames of other nodes
        return []

    def _bad_command_frame(self, frame: Frame, exc: FrameError) -> list[Frame]:
        self.counters[exc.kind] += 1
        kind = self.protocol.kind_of(frame.arbitration_id)
        if kind is None or kind[0] != "JointCommand":
            return []
        module = self.modules[kind[1]]
        return self._emcy_frames(module.bad_frame("crc" if isinstance(exc, CrcError) else "dlc"))

    def _on_nmt(self, message: Nmt, now: float) -> list[Frame]:
        out: list[Frame] = []
        targets = self._order if message.node_id == 0 else [message.node_id]
        for node_id in targets:
            module = self.modules.get(node_id)
            if module is None:
                continue
            changed, emcys = module.on_nmt(message.command)
            out += self._emcy_frames(emcys)
            if changed and module.state == NmtState.OPERATIONAL:
                self._sync.reset()
            if changed:
                if module.state == NmtState.PRE_OPERATIONAL and message.command >= 0x81:
                    # A reset: the boot-up message, and the first heartbeat one period later (a master
                    # waiting for the boot-up must not find a heartbeat on its heels).
                    self.encoders[self._order.index(node_id)].reset()
                    out.append(self.protocol.heartbeat(node_id, NmtState.BOOT_UP))
                    self._quiet_until[node_id] = now + self.rig.firmware.heartbeat_period
                    continue
                out.append(self.protocol.heartbeat(node_id, module.state))
        return out

    def _on_counterless_sync(self, now: float) -> list[Frame]:
        """A SYNC without a counter byte: always a new cycle of one period; the JointState counter
        then runs on by one (the modules' own count)."""
        self.counters["sync_without_counter"] += 1
        self._answered_at = now
        if self.mode == "realtime":
            self._integrate_to_wall(now)
        self.silence.heard(now)
        self._sync_counter = self._sync_counter % SYNC_COUNTER_MAX + 1
        if self.mode == "lockstep":
            self._integrate(self.period)
        self.cycles += 1
        return self._sample(1)

    def _on_sdo(self, server: ModuleObjects, data: bytes) -> list[Frame]:
        if len(data) != 8:
            self.counters["bad_dlc"] += 1
            return []
        if server.module.state == NmtState.STOPPED:      # CiA 301: no SDO in STOPPED
            return []
        return server.request(data)

    def _server(self, arbitration_id: int) -> ModuleObjects:
        server = self._sdo_servers.get(arbitration_id)
        if server is None:
            index = self._sdo_ids[arbitration_id]
            server = self._sdo_servers[arbitration_id] = ModuleObjects(
                self._modules[index], self.rig.firmware.heartbeat_period, lambda: self._sensed(index))
        return server

    def _sensed(self, index: int) -> tuple[float, float, float, int]:
        """Module `index`'s sensors now (an SDO read; no encoder velocity state touched)."""
        q, v, tau = self.plant.readings()
        return self.encoders[index].quantize(q[index]), v[index], tau[index], self._sync_counter

    def _on_sync(self, counter: int) -> list[Frame]:
        periods = self._sync.accept(counter)
        if periods == 0:            # repeated, stale or corrupt counter: no new cycle
            return []
        self._sync_counter = counter
        if self.mode == "lockstep":
            for _ in range(periods):
                self._integrate(self.period)
        self.cycles += 1
        return self._sample(periods)

    # ---- time --------------------------------------------------------------------------------
    def tick(self, now: float) -> list[Frame]:
        """Called by the runner when idle: heartbeats, realtime integration, idle watchdog."""
        held = self._status_held_since
        out = self._take_after_answer() if held is not None and now - held >= self.period / 2 else []
        if self.silence.late(now):
            # The controller is late or dead: the arm keeps moving under the last command, and the
            # command watchdog and the limits must see it (else a dead controller's torque stays).
            self._integrate_to_wall(now)
            out += self._supervise()
        idle = self.silence.idle(now)
        if idle is not None:
            for module in self.modules.values():
                if module.enabled and module.last_command_time is not None:
                    out += self._emcy_frames(module.raise_fault(Fault.IDLE_WATCHDOG, round(idle * 1e3)))
        if self._last_heartbeat is None or now - self._last_heartbeat >= self.rig.firmware.heartbeat_period:
            self._last_heartbeat = now
            quiet = self._quiet_until
            out += [self.protocol.heartbeat(n, self.modules[n].state) for n in self._order
                    if not quiet or quiet.get(n, now) <= now]
        return out

    def excuse_stall(self, seconds: float) -> None:
        """The simulator itself was not running for `seconds` (VM, CPU starvation). Lockstep: that
        silence is not the controller's, so the idle watchdog does not count it."""
        self.silence.excuse(seconds)

    @property
    def sim_time(self) -> float:
        return self.physics.sim_time

    def _integrate_to_wall(self, now: float) -> None:
        modules = self._modules
        self.physics.integrate_to_wall(now, [m.applied_torque() for m in modules],
                                       [not m.torque_active for m in modules])

    def _integrate(self, dt: float) -> None:
        modules = self._modules
        torques, locked = [m.applied_torque() for m in modules], [not m.torque_active for m in modules]
        delay = self._command_delay
        if delay:
            # The command of this period takes effect `delay` after its SYNC; the one before acts until then.
            held = self._held or (torques, locked)
            self.physics.integrate(delay, *held)
            self.physics.integrate(dt - delay, torques, locked)
            self._held = (torques, locked)
            return
        self.physics.integrate(dt, torques, locked)

    # ---- sensing -----------------------------------------------------------------------------
    def _supervise(self) -> list[Frame]:
        """Command watchdog and position/velocity limits of every module, at the current state."""
        q, v, _ = self.plant.readings()
        return self._supervise_at(q, v)

    def _supervise_at(self, q, v) -> list[Frame]:
        out: list[Frame] = []
        now = self.sim_time
        for module, position, velocity in zip(self._modules, q, v):
            emcys = module.supervise(now, position, velocity)
            if emcys:
                out += self._emcy_frames(emcys)
        return out

    def _sample(self, periods: int = 1) -> list[Frame]:
        q, v, tau_s = self.plant.readings()
        out = self._supervise_at(q, v)
        elapsed = None if periods == 1 else periods * self.period     # lockstep: whole periods
        if self.mode == "realtime":
            elapsed = None
            if self._last_sample_time is not None and self.sim_time - self._last_sample_time > MIN_STEP_S:
                elapsed = self.sim_time - self._last_sample_time
            self._last_sample_time = self.sim_time
        counter = self._sync_counter & 0xF
        encode = self.protocol.joint_state_frame
        for node_id, module, encoder, sensor, theta, tau in zip(
                self._order, self._modules, self.encoders, self.torque_sensors, q, tau_s):
            position, velocity = encoder.sample(theta, elapsed)
            out.append(encode(node_id, _clamp(position, _POSITION_RANGE), _clamp(velocity, _VELOCITY_RANGE),
                              _clamp(sensor.read(tau), _TORQUE_RANGE), counter, module.status_bits()))
        if self.cycles % self._status_every == 0:
            if self._realtime:
                self._status_held_since = self._answered_at
                self._commands_awaited = len(self._modules)
            else:
                out += self._status_frames()
        return out

    def _status_frames(self) -> list[Frame]:
        return [self._status_frame(i, n) for i, n in enumerate(self._order)]

    def _take_after_answer(self) -> list[Frame]:
        """Realtime: the periodic status due at the last SYNC, sent once the controller is done
        with the cycle (with the period's last command, or at a tick half a period after the SYNC
        when the commands do not all come), so that the frames it must answer and send are not
        queued behind frames it need not."""
        self._status_held_since = None
        return self._status_frames()

    def _status_frame(self, index: int, node_id: int) -> Frame:
        module = self.modules[node_id]
        torque_constant = 0.1   # N·m/A -- assumption for the simulated drive
        return self.protocol.joint_status(JointStatus(
            node_id, _clamp(module.applied_torque() / torque_constant, 32.0), 35.0, 24.0,
            module.faults & 0xFF, PROTOCOL_VERSION))

    def _emcy_frames(self, emcys: list[Emcy]) -> list[Frame]:
        if emcys and self.on_emcy is not None:
            for emcy in emcys:
                self.on_emcy(emcy)
        return [self.protocol.emcy(e) for e in emcys]

    def link_counters(self) -> dict[str, int]:
        """Frames the nodes discarded or made up for: bad CRC/DLC, unknown ids, SYNC gaps."""
        counts = Counter(self.counters)
        counts.update(self.physics.counters)
        counts.update(self._sync.counts)
        for module in self.modules.values():
            counts["counter_repeats"] += module.counters.counter_repeats
            counts["counter_jumps"] += module.counters.counter_jumps
        return {k: v for k, v in sorted(counts.items()) if v}

    # ---- introspection (tests, tools) --------------------------------------------------------
    def fault_summary(self) -> str:
        return ", ".join(f"node {n}: 0x{m.faults:02X}" for n, m in self.modules.items())

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        return self.physics.truth()
