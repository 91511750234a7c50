"""firmware_sim as mus_hil's `Simulator` (mus_hil.simulation): the arm and its bus runner."""

from __future__ import annotations

import threading

from firmware_sim.compiled_stage import prefer_compiled
from firmware_sim.families import EmulatedArm, make_arm
from firmware_sim.runner import SimRunner, start_in_thread
from mus_hil.ports import Port
from mus_hil.protocol import Protocol
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides

JOIN_TIMEOUT_S = 5.0     # a runner thread answers stop() within one receive timeout (1 ms)


class _Served:
    def __init__(self, runner: SimRunner, thread: threading.Thread) -> None:
        self._runner = runner
        self._thread = thread

    @property
    def error(self) -> BaseException | None:
        return self._runner.error

    def stop(self) -> None:
        self._runner.stop()
        self._thread.join(JOIN_TIMEOUT_S)


class FirmwareSimulator:
    """The rig's drive family emulated on one coupled plant (firmware_sim.families), served by a SimRunner."""

    def arm(self, rig: RigConfig, protocol: Protocol, mode: str,
            overrides: SimOverrides | None = None) -> EmulatedArm:
        return make_arm(rig, protocol, mode, overrides)

    def serve(self, port: Port, arm: EmulatedArm) -> _Served:
        runner = SimRunner(port, arm)
        return _Served(runner, start_in_thread(runner))

    def expect_many_runs(self) -> None:
        prefer_compiled()

    def program(self) -> list[str]:
        return ["-m", "firmware_sim.cli"]


SIMULATOR = FirmwareSimulator()
