"""Every MIT-protocol actuator of a rig (firmware_sim/mit/actuator.py) on the shared plant
(firmware_sim/arm_plant.py). No I/O.

Each reply is the state when its frame arrived; a command's torque acts from then on. Lockstep:
simulated time advances one period per command round -- when a joint already commanded in this
round is commanded again (the others' commands arrived or were lost), the plant is first
integrated one period under every joint's torque; a frame byte-identical to the frame just
before it is a duplicated copy (answered, no new period). Realtime: before a frame is acted on
the plant is integrated up to the frame's time on the bus, and while the controller is silent it
follows the wall clock (so the actuators' CAN timeout trips on time).

Assumptions: the actuator's velocity estimate is the joint's true velocity (the reply's 12-bit
field is then its only error); its position is the rig's encoder (`encoder_counts_per_rev` per
joint turn); the current loop is ideal (the reply's torque is the torque applied); kp/kd act on
the state at the start of each integration step (exact for torque control, kp = kd = 0); a joint
in rest mode is held where it is (the arm resting on its stops -- a real unbraked arm falls).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from firmware_sim.arm_plant import ArmPlant
from firmware_sim.controller_silence import ControllerSilence
from firmware_sim.mit.actuator import MitActuator
from mus_hil.drives.mit.codec import SPECIAL_FRAMES, firmware_reply
from mus_hil.drives.mit.settings import mit_settings
from mus_hil.protocol import Frame
from mus_hil.protocol.messages import REMOTE_FLAG
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides


class MitArm:
    """The rig's MIT actuators, sharing one plant."""

    def __init__(self, rig: RigConfig, *, mode: str = "lockstep", overrides: SimOverrides = SimOverrides()) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        settings = mit_settings(rig)
        self.rig = rig
        self.mode = mode
        self.period = rig.cycle_period
        self.physics = ArmPlant(rig, overrides)
        self.plant = self.physics.plant
        self.master_id = settings.master_id
        self.actuators = [MitActuator(n, r, settings.actuator_timeout) for n, r in zip(rig.node_ids, settings.ranges)]
        self._index = {a.motor_id: i for i, a in enumerate(self.actuators)}
        self._gear = [m.truth.gear_ratio for m in rig.modules]
        self.cycles = 0
        self.counters: Counter[str] = Counter()
        self.on_emcy: Callable[..., None] | None = None        # MIT actuators send no fault messages
        self.on_foreign: Callable[[Frame], None] | None = None
        self._round: set[int] = set()
        self._previous: tuple[int, bytes] | None = None
        self.silence = ControllerSilence(mode, self.period, rig.firmware.idle_watchdog, self.counters)

    @property
    def sim_time(self) -> float:
        return self.physics.sim_time

    # ---- lifecycle -------------------------------------------------------------------------
    def boot(self, now: float) -> list[Frame]:
        """Power-up: rest mode, silent (MIT actuators speak only when spoken to)."""
        if self.mode == "realtime":
            self.physics.start_wall_clock(now)
        return []

    # ---- frames ----------------------------------------------------------------------------
    def handle(self, frame: Frame, now: float) -> list[Frame]:
        arbitration_id = frame.arbitration_id
        if arbitration_id < 0:
            return []
        if arbitration_id & REMOTE_FLAG:
            self.counters["remote_frames"] += 1
            return []
        i = self._index.get(arbitration_id)
        if i is None:
            if arbitration_id == self.master_id:     # a reply this simulator did not send
                self.counters["foreign_sender"] += 1
                if self.on_foreign is not None:
                    self.on_foreign(frame)
            else:
                self.counters["ignored"] += 1
            return []
        key = (arbitration_id, frame.data)
        duplicate, self._previous = key == self._previous, key
        command = len(frame.data) == 8 and frame.data not in SPECIAL_FRAMES
        if self.mode == "realtime":
            self.silence.heard(now)
            self._integrate_to_wall(now)
        elif command and i in self._round and not duplicate:
            self._advance()
        actuator = self.actuators[i]
        angle = self._angle(i)
        if not actuator.on_frame(frame.data, self.sim_time, angle):
            self.counters["bad_dlc"] += 1
            return []
        if command:
            self._round.add(i)
        return [self._reply(i)]

    def _angle(self, i: int) -> float:
        q, _, _ = self.physics.readings()
        return self.physics.encoders[i].quantize(q[i])

    def _reply(self, i: int) -> Frame:
        actuator = self.actuators[i]
        _, v, _ = self.physics.readings()
        position = self._angle(i) - actuator.zero_offset
        torque = actuator.output_torque(position, v[i])
        return Frame(self.master_id, firmware_reply(actuator.motor_id, position, v[i], torque, actuator.ranges))

    # ---- time ------------------------------------------------------------------------------
    def _torques(self) -> tuple[list[float], list[bool]]:
        """Motor-side torques at the present state, and which joints are held (rest mode)."""
        q, v, _ = self.physics.readings()
        torques, locked = [], []
        for i, actuator in enumerate(self.actuators):
            position = self.physics.encoders[i].quantize(q[i]) - actuator.zero_offset
            torques.append(actuator.output_torque(position, v[i]) / self._gear[i])
            locked.append(not actuator.motor_mode)
        return torques, locked

    def _advance(self) -> None:
        """Lockstep: one period under every joint's torque."""
        torques, locked = self._torques()
        self.physics.integrate(self.period, torques, locked)
        self.cycles += 1
        self._round = set()
        self._supervise()

    def _integrate_to_wall(self, now: float) -> None:
        torques, locked = self._torques()
        before = self.sim_time
        self.physics.integrate_to_wall(now, torques, locked)
        self.cycles += round((self.sim_time - before) / self.period)
        self._supervise()

    def _supervise(self) -> None:
        for actuator in self.actuators:
            actuator.supervise(self.sim_time)

    def tick(self, now: float) -> list[Frame]:
        """Realtime: a silent controller leaves the arm under its last command, on the wall clock."""
        if self.silence.late(now):
            self._integrate_to_wall(now)
        return []

    def excuse_stall(self, seconds: float) -> None:
        """Nothing here runs on the wall clock in lockstep; realtime follows the wall as it is."""

    # ---- reports ---------------------------------------------------------------------------
    def link_counters(self) -> dict[str, int]:
        counts = Counter(self.counters)
        counts.update(self.physics.counters)
        for actuator in self.actuators:
            counts["actuator_timeouts"] += actuator.timeouts
        return {k: v for k, v in sorted(counts.items()) if v}

    def fault_summary(self) -> str:
        return ", ".join(f"actuator {a.motor_id}: {'motor mode' if a.motor_mode else 'rest mode'}, "
                         f"{a.timeouts} CAN timeouts" for a in self.actuators)

    def truth(self):
        return self.physics.truth()
