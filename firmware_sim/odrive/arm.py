"""Every ODrive axis of a rig, and its torque-sensor node, on the shared plant (ArmPlant).

The axes answer requests (a data frame of length 0, or RTR, on a message's id) with that
message, send heartbeats on their own timer, apply the last torque set-point in closed loop, and
disarm on a starved watchdog, a limit, Estop or an injected error (axis.py).

Time. Lockstep: the plant advances one cycle period per round of requests -- a request for a
message an axis was already asked for since the last step starts the next round -- and the
sensor node sends, and heartbeats fall due, on that simulated time, before the round is
answered; so a lockstep run is the same on every transport. Idle for the rig's idle watchdog
(wall time) while enabled, the axes disarm with WATCHDOG_TIMER_EXPIRED as a starved ODrive
would. Realtime: before any frame to an axis is acted on the plant is integrated to the frame's
time; the sensor node and the heartbeats run on the wall clock in `tick`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np

from firmware_sim.arm_plant import ArmPlant
from firmware_sim.controller_silence import ControllerSilence
from firmware_sim.odrive.axis import Axis
from firmware_sim.odrive.sensor_node import SensorNode
from mus_hil.drives.odrive import codec
from mus_hil.drives.odrive.definition import AxisError, AxisState, Cmd, error_names, split_id
from mus_hil.errors import FrameError
from mus_hil.protocol.messages import REMOTE_FLAG, Frame
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides

TWO_PI = 2.0 * np.pi
_ANSWERED = (Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_TORQUES, Cmd.HEARTBEAT, Cmd.GET_ERROR, Cmd.GET_VERSION,
             Cmd.GET_BUS_VOLTAGE_CURRENT)
BUS_VOLTAGE = 24.0        # V, the simulated supply -- assumption
FIRMWARE_VERSION = (0, 6, 10)     # what Get_Version reports -- assumption
HARDWARE_VERSION = (4, 4, 58)     # ODrive Pro's major, minor, variant as Get_Version reports them -- assumption


class OdriveArm:
    """The rig's ODrive axes and torque-sensor node as one emulated arm (firmware_sim.families)."""

    def __init__(self, rig: RigConfig, mode: str = "lockstep", overrides: SimOverrides = SimOverrides()) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        self.rig = rig
        self.mode = mode
        self.period = rig.cycle_period
        self.physics = ArmPlant(rig, overrides)
        self.plant = self.physics.plant
        self.nodes = rig.node_ids
        self._index = {n: i for i, n in enumerate(self.nodes)}
        self.axes = [Axis(m.node_id, m.limits.torque, rig.firmware.watchdog) for m in rig.modules]
        self._gear = [m.truth.gear_ratio for m in rig.modules]
        self.sensor = SensorNode(rig)
        self.cycles = 0
        self.counters: Counter[str] = Counter()
        self.on_emcy: Callable[[str], None] | None = None      # an axis disarmed (firmware-sim prints it)
        self.on_foreign: Callable[[Frame], None] | None = None
        self._asked: set[tuple[int, int]] = set()
        self._samples: list[tuple[float, float]] = [(0.0, 0.0)] * len(self.nodes)
        self._torque_readings = [0.0] * len(self.nodes)
        self._last_heartbeat: float | None = None             # on the sample clock (simulated time)
        self._last_wall_heartbeat: float | None = None
        self._last_sensor: float | None = None
        self.silence = ControllerSilence(mode, self.period, rig.firmware.idle_watchdog, self.counters)
        self._sampled_at: list[float | None] = [None] * len(self.nodes)
        self._schedule: list[tuple[float, Callable[[], None]]] = []
        self.deaf: set[int] = set()         # fault injection: axes that hear nothing

    @property
    def sim_time(self) -> float:
        return self.physics.sim_time

    # ---- fault injection (tests, experiments) --------------------------------------------------
    def at(self, sim_time: float, action: Callable[[], None]) -> None:
        """Run `action` when the plant has been integrated to `sim_time`."""
        self._schedule.append((sim_time, action))
        self._schedule.sort(key=lambda entry: entry[0])

    def inject_error(self, node_id: int, bits: int = AxisError.DRV_FAULT) -> None:
        self._disarm(self.axes[self._index[node_id]], bits)

    # ---- lifecycle ----------------------------------------------------------------------------
    def boot(self, now: float) -> list[Frame]:
        """Power-up: every axis IDLE, a first heartbeat each."""
        self._last_wall_heartbeat = now
        self._last_heartbeat = self.sim_time
        self._last_sensor = now
        if self.mode == "realtime":
            self.physics.start_wall_clock(now)
        self._sample_all()
        # No sensor frame at power-up: a controller that starts later never sees it, one in the same
        # process would, and seeded link faults count a message's frames; the sensor's first frame
        # goes out with the first round (lockstep) or the first tick (realtime).
        return self._heartbeats()

    # ---- frames -------------------------------------------------------------------------------
    def handle(self, frame: Frame, now: float) -> list[Frame]:
        arbitration_id = frame.arbitration_id
        if arbitration_id < 0:
            return []
        remote = bool(arbitration_id & REMOTE_FLAG)
        arbitration_id &= 0x7FF if remote else 0x1FFF_FFFF
        if arbitration_id in self.sensor.ids:
            return self._foreign(frame)        # the sensor node's id, sent by someone else
        node, cmd = split_id(arbitration_id)
        i = self._index.get(node)
        if i is None or arbitration_id > 0x7FF:
            self.counters["ignored"] += 1
            return []
        if node in self.deaf:
            self.counters["deaf_dropped"] += 1
            return []
        axis = self.axes[i]
        self.silence.heard(now)
        out: list[Frame] = []
        if self.mode == "realtime":
            self._integrate_to_wall(now)
            out += self._supervise()
        request = remote or (not frame.data and cmd in _ANSWERED)
        if request:
            if self.mode == "lockstep" and (node, cmd) in self._asked:
                out += self._step()
            elif self.mode == "lockstep" and not self._asked:
                # The first round since power-up: its sample is the power-up sample, and the sensor
                # node (cyclic on a real rig) has its reading out before it, as at every step.
                out += self.sensor.frames(self._torque_readings)
            self._asked.add((node, cmd))
        axis.feed(self.sim_time)
        if request:
            return out + self._answer(i, node, cmd)
        try:
            out += self._command(axis, cmd, frame)
        except FrameError as exc:
            self.counters[exc.kind] += 1
        return out

    def _command(self, axis: Axis, cmd: int, frame: Frame) -> list[Frame]:
        if cmd == Cmd.SET_INPUT_TORQUE:
            axis.set_input_torque(codec.decode_input_torque(frame))
        elif cmd == Cmd.SET_AXIS_STATE:
            # Emulation: the new state goes out at once (a real axis shows it in its next cyclic
            # heartbeat); simulated time does not pass while the controller waits for it.
            if axis.request_state(codec.decode_u32(frame, "Set_Axis_State"), self.sim_time):
                return [self._heartbeat(axis)]
        elif cmd == Cmd.SET_CONTROLLER_MODE:
            axis.set_controller_mode(*codec.decode_u32_pair(frame, "Set_Controller_Mode"))
        elif cmd == Cmd.ESTOP:
            self._disarm(axis, AxisError.ESTOP_REQUESTED)
        elif cmd == Cmd.CLEAR_ERRORS:
            axis.clear_errors()
        elif cmd in (Cmd.HEARTBEAT, Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_TORQUES, Cmd.GET_ERROR):
            return self._foreign(frame)        # an axis's own message, sent by someone else
        else:
            self.counters["unused_command"] += 1
        return []

    def _answer(self, i: int, node: int, cmd: int) -> list[Frame]:
        axis = self.axes[i]
        if self.mode == "realtime" and cmd == Cmd.GET_ENCODER_ESTIMATES:
            self._sample_encoder(i)
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            position, velocity = self._samples[i]
            turns = self._gear[i] / TWO_PI
            return [codec.encoder_estimates(node, position * turns, velocity * turns)]
        if cmd == Cmd.GET_TORQUES:
            return [codec.torques(node, axis.input_torque, axis.applied_torque())]
        if cmd == Cmd.HEARTBEAT:
            return [self._heartbeat(axis)]
        if cmd == Cmd.GET_ERROR:
            return [codec.error_report(node, axis.errors, axis.disarm_reason)]
        if cmd == Cmd.GET_VERSION:
            return [codec.version(node, 2, HARDWARE_VERSION, FIRMWARE_VERSION)]
        return [codec.bus_voltage_current(node, BUS_VOLTAGE, 0.0)]

    def _foreign(self, frame: Frame) -> list[Frame]:
        self.counters["foreign_sender"] += 1
        if self.on_foreign is not None:
            self.on_foreign(frame)
        return []

    # ---- time ---------------------------------------------------------------------------------
    def _step(self) -> list[Frame]:
        """Lockstep: one period of physics, then what falls due on simulated time."""
        self._asked.clear()
        self.physics.integrate(self.period, self._torques(), self._locked())
        self.cycles += 1
        out = self._due()
        out += self._supervise()
        self._sample_all()
        out += self.sensor.frames(self._torque_readings)
        due = self._last_heartbeat is None or \
            self.sim_time - self._last_heartbeat >= self.rig.firmware.heartbeat_period - 1e-9
        if due:
            self._last_heartbeat = self.sim_time
            out += self._heartbeats()
        return out

    def tick(self, now: float) -> list[Frame]:
        """Called by the runner when idle."""
        out: list[Frame] = []
        firmware = self.rig.firmware
        if self.mode == "realtime":
            self._integrate_to_wall(now)
            out += self._due() + self._supervise()
            if self._last_sensor is None or now - self._last_sensor >= self.period:
                self._last_sensor = now
                self._read_torques()
                self.cycles += 1
                out += self.sensor.frames(self._torque_readings)
        elif self.silence.idle(now) is not None:
            for axis in self.axes:
                if axis.closed_loop:
                    out += self._disarm(axis, AxisError.WATCHDOG_TIMER_EXPIRED)
        if self._last_wall_heartbeat is None or now - self._last_wall_heartbeat >= firmware.heartbeat_period:
            self._last_wall_heartbeat = now
            out += self._heartbeats()
        return out

    def excuse_stall(self, seconds: float) -> None:
        self.silence.excuse(seconds)

    def _integrate_to_wall(self, now: float) -> None:
        self.physics.integrate_to_wall(now, self._torques(), self._locked())

    def _torques(self) -> list[float]:
        return [axis.applied_torque() for axis in self.axes]

    def _locked(self) -> list[bool]:
        return [not axis.closed_loop for axis in self.axes]

    def _due(self) -> list[Frame]:
        """Run the scheduled fault injections that fell due (their effect shows in what follows)."""
        while self._schedule and self._schedule[0][0] <= self.sim_time + 1e-12:
            _, action = self._schedule.pop(0)
            action()
        return []

    # ---- sensing and supervision --------------------------------------------------------------
    def _sample_all(self) -> None:
        """Lockstep (and boot): every encoder and torque sensor at the current state."""
        q, _, tau = self.physics.readings()
        for i, (encoder, sensor) in enumerate(zip(self.physics.encoders, self.physics.torque_sensors)):
            self._samples[i] = encoder.sample(q[i])
            self._torque_readings[i] = sensor.read(tau[i])
            self._sampled_at[i] = self.sim_time

    def _sample_encoder(self, i: int) -> None:
        """Realtime: one encoder, its velocity over the time since its own last sample."""
        q, _, _ = self.physics.readings()
        last = self._sampled_at[i]
        elapsed = self.sim_time - last if last is not None and self.sim_time - last > 1e-6 else None
        self._samples[i] = self.physics.encoders[i].sample(q[i], elapsed)
        self._sampled_at[i] = self.sim_time

    def _read_torques(self) -> None:
        _, _, tau = self.physics.readings()
        for i, sensor in enumerate(self.physics.torque_sensors):
            self._torque_readings[i] = sensor.read(tau[i])

    def _supervise(self) -> list[Frame]:
        q, v, _ = self.physics.readings()
        out: list[Frame] = []
        for axis, module, position, velocity in zip(self.axes, self.rig.modules, q, v):
            bits = axis.supervise(self.sim_time, velocity, position, module.limits)
            if bits:
                out += self._announce(axis, bits)
        return out

    def _disarm(self, axis: Axis, bits: int) -> list[Frame]:
        axis.raise_error(bits)
        return self._announce(axis, bits)

    def _announce(self, axis: Axis, bits: int) -> list[Frame]:
        """An axis disarmed: firmware-sim says so; the controller learns it from the heartbeat."""
        self.counters["disarms"] += 1
        if self.on_emcy is not None:
            self.on_emcy(f"node {axis.node_id} disarmed: {error_names(bits)}")
        return []

    def _heartbeat(self, axis: Axis) -> Frame:
        return codec.heartbeat(codec.Heartbeat(axis.node_id, axis.errors, axis.state, 0, 0))

    def _heartbeats(self) -> list[Frame]:
        return [self._heartbeat(axis) for axis in self.axes]

    # ---- introspection ------------------------------------------------------------------------
    def link_counters(self) -> dict[str, int]:
        counts = Counter(self.counters)
        for axis in self.axes:
            counts.update(axis.counters)
        counts.update(self.physics.counters)
        return {k: v for k, v in sorted(counts.items()) if v}

    def fault_summary(self) -> str:
        return ", ".join(f"node {a.node_id}: {AxisState(a.state).name} errors {error_names(a.errors)}"
                         for a in self.axes)

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        return self.physics.truth()
