"""Every CiA 402 drive of a rig on the shared plant (firmware_sim/arm_plant.py): the frames, the
time, and the cycle semantics of the project's own modules (README, "Cycle semantics").

At a SYNC taken as a new cycle -- with its counter by the same rule as the project's modules
(mus_hil/protocol/sync_window.py), without one always, one period -- the plant is first
integrated over the periods it closes (lockstep) or to the frame's time on the bus (realtime),
then every drive samples its sensors and sends its TPDOs. RPDOs take effect when received (or at
the next SYNC, for a synchronous RPDO). Heartbeats follow each drive's producer time on the
runner's clock; the command watchdog and limits run on simulated time.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

from firmware_sim.arm_plant import ArmPlant
from firmware_sim.cia402.drive_node import DriveNode
from firmware_sim.controller_silence import ControllerSilence
from firmware_sim.faults import EMCY_CODES, Fault
from mus_hil.drives.cia402.config import cia402_config
from mus_hil.drives.cia402.configure import default_eds_path
from mus_hil.protocol import Emcy, Frame, NmtState
from mus_hil.protocol.messages import REMOTE_FLAG
from mus_hil.protocol.sync_window import SyncTracker
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides

NMT_ID, SYNC_ID = 0x000, 0x080
_FAULT_OF_CODE = {code: fault for fault, (code, _) in EMCY_CODES.items()}
_I32, _I16 = 2**31 - 1, 2**15 - 1


def _clamp(value: int, limit: int) -> int:
    return limit if value > limit else -limit if value < -limit else value


class Cia402Arm:
    """The rig's CiA 402 drives (one DriveNode each) on one ArmPlant."""

    def __init__(self, rig: RigConfig, *, mode: str = "lockstep", overrides: SimOverrides = SimOverrides()) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {mode!r}")
        self.rig = rig
        self.mode = mode
        self.period = rig.cycle_period
        self.physics = ArmPlant(rig, overrides)
        self.plant = self.physics.plant
        config = cia402_config(rig)
        eds = str(default_eds_path())
        self.drives = [DriveNode(m.node_id, units, m.limits, rig.firmware, eds)
                       for m, units in zip(rig.modules, config.units)]
        self._by_node = {d.node_id: d for d in self.drives}
        self._own_ids = frozenset(base + d.node_id for d in self.drives for base in (0x080, 0x180, 0x280, 0x580, 0x700))
        self.cycles = 0
        self.counters: Counter[str] = Counter()
        self._sync = SyncTracker()
        self._next_heartbeat: dict[int, float] = {}
        self.silence = ControllerSilence(mode, self.period, rig.firmware.idle_watchdog, self.counters)
        self._last_sample_time: float | None = None
        self.on_emcy: Callable[[Emcy], None] | None = None
        self.on_foreign: Callable[[Frame], None] | None = None

    @property
    def sim_time(self) -> float:
        return self.physics.sim_time

    # ---- lifecycle -----------------------------------------------------------------------------
    def boot(self, now: float) -> list[Frame]:
        """Power-up: each drive's boot-up message; its first heartbeat one producer time later."""
        self.physics.start_wall_clock(now)
        for drive in self.drives:
            self._schedule_heartbeat(drive, now)
        return [d.boot_up() for d in self.drives]

    def _schedule_heartbeat(self, drive: DriveNode, now: float) -> None:
        period = drive.heartbeat_period
        self._next_heartbeat[drive.node_id] = now + period if period > 0 else math.inf

    # ---- frames ---------------------------------------------------------------------------------
    def handle(self, frame: Frame, now: float) -> list[Frame]:
        arbitration_id = frame.arbitration_id
        if arbitration_id < 0:
            return []
        if arbitration_id & REMOTE_FLAG:
            self.counters["remote_frames"] += 1
            return []
        data = frame.data
        if arbitration_id == SYNC_ID:
            return self._on_sync(data, now)
        if arbitration_id == NMT_ID:
            return self._on_nmt(data, now)
        base, node = arbitration_id & ~0x7F, arbitration_id & 0x7F
        drive = self._by_node.get(node)
        if drive is not None and base == 0x600:
            self.silence.heard(now)
            if len(data) != 8:
                self.counters["bad_dlc"] += 1
                return []
            if drive.nmt == NmtState.STOPPED:
                return []
            self._sense(self.drives.index(drive))         # an SDO read sees the joint as it is now
            return self._emcys(drive.od.request(data))
        if drive is not None and arbitration_id == drive.rpdo_id():
            self.silence.heard(now)
            if self.mode == "realtime":
                self._integrate_to_wall(now)
            return self._emcys(drive.on_rpdo(data, self.sim_time))
        if arbitration_id in self._own_ids:
            self.counters["foreign_sender"] += 1     # a drive's own id that this simulator did not send
            if self.on_foreign is not None:
                self.on_foreign(frame)
            return []
        self.counters["ignored"] += 1
        return []

    def _on_nmt(self, data: bytes, now: float) -> list[Frame]:
        if len(data) != 2:
            self.counters["bad_dlc"] += 1
            return []
        self.silence.heard(now)
        if self.mode == "realtime":
            self._integrate_to_wall(now)
        command, target = data[0], data[1]
        out: list[Frame] = []
        for drive in self.drives:
            if target not in (0, drive.node_id):
                continue
            before = drive.nmt
            frames, rebooted = drive.on_nmt(command)
            out += self._emcys(frames)
            if rebooted:
                index = self.drives.index(drive)
                self.physics.encoders[index].reset()
                self._schedule_heartbeat(drive, now)
            if drive.nmt == NmtState.OPERATIONAL and before != NmtState.OPERATIONAL:
                self._sync.reset()
        return out

    def _on_sync(self, data: bytes, now: float) -> list[Frame]:
        if len(data) > 1:
            self.counters["bad_dlc"] += 1
            return []
        periods = self._sync.accept(data[0]) if data else 1     # without a counter: every SYNC is new
        if periods == 0:
            return []
        self.silence.heard(now)
        if self.mode == "lockstep":
            for _ in range(periods):
                self._integrate(self.period)
        else:
            self._integrate_to_wall(now)
        self.cycles += 1
        return self._sample(periods)

    # ---- time ------------------------------------------------------------------------------------
    def tick(self, now: float) -> list[Frame]:
        out: list[Frame] = []
        if self.silence.late(now):
            self._integrate_to_wall(now)
            out += self._supervise()
        if self.silence.idle(now) is not None:
            for drive in self.drives:
                if drive.torque_active and drive.last_command_time is not None:
                    out += self._emcys(drive.raise_fault(Fault.IDLE_WATCHDOG))
        for drive in self.drives:
            due = self._next_heartbeat[drive.node_id]
            if drive.heartbeat_period <= 0:                    # 0x1017 = 0: the producer is off
                self._next_heartbeat[drive.node_id] = math.inf
            elif due == math.inf:                              # switched on again: one period from now
                self._schedule_heartbeat(drive, now)
            elif now >= due:
                out.append(drive.heartbeat())
                self._schedule_heartbeat(drive, now)
        return out

    def excuse_stall(self, seconds: float) -> None:
        self.silence.excuse(seconds)

    def _torques(self) -> tuple[list[float], list[bool]]:
        return [d.applied_torque() for d in self.drives], [not d.torque_active for d in self.drives]

    def _integrate(self, dt: float) -> None:
        self.physics.integrate(dt, *self._torques())

    def _integrate_to_wall(self, now: float) -> None:
        self.physics.integrate_to_wall(now, *self._torques())

    # ---- sensing ---------------------------------------------------------------------------------
    def _supervise(self) -> list[Frame]:
        q, v, _ = self.physics.readings()
        out: list[Frame] = []
        for drive, position, velocity in zip(self.drives, q, v):
            out += self._emcys(drive.supervise(self.sim_time, position, velocity))
        return out

    def _sample(self, periods: int) -> list[Frame]:
        out = self._supervise()
        q, _, tau = self.physics.readings()
        elapsed = None if periods == 1 else periods * self.period
        if self.mode == "realtime":
            elapsed = None
            if self._last_sample_time is not None and self.sim_time - self._last_sample_time > 1e-6:
                elapsed = self.sim_time - self._last_sample_time
            self._last_sample_time = self.sim_time
        for drive, encoder, sensor, theta, torque in zip(self.drives, self.physics.encoders,
                                                         self.physics.torque_sensors, q, tau):
            position, velocity = encoder.sample(theta, elapsed)
            units = drive.units
            sensed = drive.sensed
            sensed.position = _clamp(units.position_increments(position), _I32)
            sensed.velocity = _clamp(units.velocity_units(velocity), _I32)
            sensed.joint_torque = _clamp(round(sensor.read(torque) / units.joint_torque_unit_nm), _I16)
            out += self._emcys(drive.on_sync(self.sim_time))
        return out

    def _sense(self, index: int) -> None:
        """One drive's sensors read outside a cycle (no encoder velocity state touched)."""
        q, v, tau = self.physics.readings()
        drive, encoder = self.drives[index], self.physics.encoders[index]
        units = drive.units
        drive.sensed.position = _clamp(units.position_increments(encoder.quantize(q[index])), _I32)
        drive.sensed.velocity = _clamp(units.velocity_units(v[index]), _I32)
        sensor = self.physics.torque_sensors[index]
        drive.sensed.joint_torque = _clamp(round(sensor.read(tau[index]) / units.joint_torque_unit_nm), _I16)

    def _emcys(self, frames: list[Frame]) -> list[Frame]:
        """Frames of the drives, with each EMCY (0x080 + node) shown to `on_emcy`."""
        if self.on_emcy is not None:
            for frame in frames:
                if frame.arbitration_id & ~0x7F == 0x080 and len(frame.data) == 8:
                    code = int.from_bytes(frame.data[:2], "little")
                    fault = _FAULT_OF_CODE.get(code)
                    self.on_emcy(Emcy(frame.arbitration_id & 0x7F, code, frame.data[2], int(fault or 0), 0))
        return frames

    # ---- reports -----------------------------------------------------------------------------------
    def link_counters(self) -> dict[str, int]:
        counts = Counter(self.counters)
        counts.update(self._sync.counts)
        counts.update(self.physics.counters)
        return {k: v for k, v in sorted(counts.items()) if v}

    def fault_summary(self) -> str:
        return ", ".join(f"node {d.node_id}: {d.state.label}" + (f" 0x{d.faults:02X}" if d.faults else "")
                         for d in self.drives)

    def truth(self):
        return self.physics.truth()


