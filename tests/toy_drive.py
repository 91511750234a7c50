"""A toy joint-drive family, defined entirely here, to prove the drive seam: its own frames, its
controller-side JointDrive, and its emulated modules on the simulator's plant.

Frames (classic CAN, node n):
- trigger 0x010: [counter 1..100] -- every node samples and answers a new counter;
- enable 0x600+n: [1] enter torque mode, [0] leave it;
- command 0x200+n: float32 torque (N·m), uint8 mode (1 torque, 0 idle);
- sample 0x280+n: int32 position (µrad), int16 velocity (mrad/s), int8 joint torque (0.02 N·m),
  uint8 tag: the trigger counter answered (bits 0-6), torque mode (bit 7);
- alive 0x700+n: [state] (0x7F waiting, 0x05 torque mode), every 100 ms of the runner's time.
No status reports, no CRC: a family as small as a drive can be.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from mus_hil.drives.base import IGNORED, Event, JointDrive, NodeAlive
from mus_hil.errors import FrameError
from mus_hil.protocol import CommandMode, Frame, JointState, NmtState, StatusBit
from mus_hil.rig import ModuleConfig, RigConfig

TRIGGER, ENABLE, COMMAND, SAMPLE, ALIVE = 0x010, 0x600, 0x200, 0x280, 0x700
COUNTER_MAX = 100
_SAMPLE = struct.Struct("<ihbB")
_COMMAND = struct.Struct("<fB")


class ToyRule:
    """Toy nodes answer every trigger whose counter differs from the last one."""

    def __init__(self) -> None:
        self.last: int | None = None

    def reset(self) -> None:
        self.last = None

    def accept(self, counter: int) -> int:
        if not 1 <= counter <= COUNTER_MAX or counter == self.last:
            return 0
        self.last = counter
        return 1


class ToyDrive(JointDrive):
    family = "toy"
    trigger_counter_max = COUNTER_MAX
    sends_reports = False

    def trigger(self, counter: int) -> Frame:
        return Frame(TRIGGER, bytes([counter]))

    def trigger_counter(self, frame: Frame) -> int | None:
        return frame.data[0] if frame.arbitration_id == TRIGGER and len(frame.data) == 1 else None

    def answer_rule(self) -> ToyRule:
        return ToyRule()

    def sample_node(self, arbitration_id: int) -> int | None:
        node = arbitration_id - SAMPLE
        return node if node in self.node_ids else None

    def commands(self, torques: Sequence[float], mode: CommandMode) -> list[Frame]:
        flag = 1 if mode == CommandMode.TORQUE else 0
        return [Frame(COMMAND + n, _COMMAND.pack(t, flag)) for n, t in zip(self.node_ids, torques)]

    def enable(self) -> list[Frame]:
        return [Frame(ENABLE + n, b"\x01") for n in self.node_ids]

    def disable(self) -> list[Frame]:
        return [Frame(ENABLE + n, b"\x00") for n in self.node_ids]

    def interpret(self, frame: Frame) -> Event:
        base, node = frame.arbitration_id & ~0x7F, frame.arbitration_id & 0x7F
        if base == SAMPLE:
            if len(frame.data) != _SAMPLE.size:
                raise FrameError("bad_dlc", "toy sample of the wrong length")
            position, velocity, torque, tag = _SAMPLE.unpack(frame.data)
            status = StatusBit.TORQUE_ENABLED if tag & 0x80 else 0
            return JointState(node, position * 1e-6, velocity * 1e-3, torque * 0.02, tag & 0x7F, status)
        if base == ALIVE and len(frame.data) == 1:
            return NodeAlive(node, frame.data[0])
        if frame.arbitration_id in (TRIGGER,) or base in (ENABLE, COMMAND):
            return IGNORED
        raise FrameError("unknown_id", f"not a toy frame: 0x{frame.arbitration_id:X}")

    def problems(self, module: ModuleConfig, sample: JointState | None, report: object | None) -> list[str]:
        return [] if sample is not None else [f"node {module.node_id} did not answer the trigger"]

    def transmits(self, arbitration_id: int) -> bool:
        return arbitration_id == TRIGGER or arbitration_id & ~0x7F in (ENABLE, COMMAND)


def toy_drive(rig: RigConfig, protocol) -> ToyDrive:
    return ToyDrive(rig.node_ids)


class ToyArm:
    """Every toy module of a rig on the simulator's plant: one period of physics per trigger."""

    mode = "lockstep"

    def __init__(self, rig: RigConfig, plant) -> None:
        self.rig = rig
        self.plant = plant
        self.nodes = rig.node_ids
        self.period = rig.cycle_period
        self.sim_time = 0.0
        self.torque = [0.0] * len(self.nodes)
        self.enabled = [False] * len(self.nodes)
        self._rule = ToyRule()
        self._last_alive: float | None = None

    def boot(self, now: float) -> list[Frame]:
        self._last_alive = now
        return self._alive()

    def handle(self, frame: Frame, now: float) -> list[Frame]:
        base, node = frame.arbitration_id & ~0x7F, frame.arbitration_id & 0x7F
        if frame.arbitration_id == TRIGGER and len(frame.data) == 1:
            if not self._rule.accept(frame.data[0]):
                return []
            self.plant.step(self.torque, self.period, locked=[not e for e in self.enabled])
            self.sim_time += self.period
            q, v, tau = self.plant.readings()
            return [Frame(SAMPLE + n, _SAMPLE.pack(round(q[i] * 1e6), round(v[i] * 1e3),
                                                   max(-127, min(127, round(tau[i] / 0.02))),
                                                   frame.data[0] | (0x80 if self.enabled[i] else 0)))
                    for i, n in enumerate(self.nodes)]
        if node in self.nodes:
            i = self.nodes.index(node)
            if base == ENABLE and frame.data:
                self.enabled[i] = frame.data[0] == 1
                if self.enabled[i]:
                    self._rule.reset()
                return [Frame(ALIVE + node, bytes([self._state(i)]))]
            if base == COMMAND and len(frame.data) == _COMMAND.size:
                torque, flag = _COMMAND.unpack(frame.data)
                self.torque[i] = torque if (flag and self.enabled[i]) else 0.0
        return []

    def tick(self, now: float) -> list[Frame]:
        if self._last_alive is None or now - self._last_alive >= 0.1:
            self._last_alive = now
            return self._alive()
        return []

    def excuse_stall(self, seconds: float) -> None: ...

    def _state(self, i: int) -> int:
        return NmtState.OPERATIONAL if self.enabled[i] else NmtState.PRE_OPERATIONAL

    def _alive(self) -> list[Frame]:
        return [Frame(ALIVE + n, bytes([self._state(i)])) for i, n in enumerate(self.nodes)]


class ToySimulator:
    """The toy family as a `Simulator` (mus_hil.simulation): its modules on the simulator's plant,
    served on a bus by the firmware's own runner (which serves any emulated modules)."""

    def arm(self, rig: RigConfig, protocol, mode: str, overrides=None) -> ToyArm:
        from firmware_sim.plant_builder import build_plant
        from mus_hil.simulation import SimOverrides
        if mode != "lockstep":
            raise ValueError("the toy modules run in lockstep only")
        return ToyArm(rig, build_plant(rig, overrides or SimOverrides()))

    def serve(self, port, arm: ToyArm):
        from firmware_sim.simulator import SIMULATOR
        return SIMULATOR.serve(port, arm)

    def expect_many_runs(self) -> None:
        from firmware_sim.simulator import SIMULATOR
        SIMULATOR.expect_many_runs()

    def program(self) -> list[str]:
        raise NotImplementedError("the toy modules have no program of their own")
