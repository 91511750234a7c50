"""The simulated joint modules as the library sees them: the interface code that runs simulator
and controller together is handed, never an import of the simulator itself.

The composition commands (demo, experiment, bench) get the implementation from
`mus_hil.cli.simulator.load_simulator()`, the one place the simulator package is named, and pass
it down as an argument (`run_simulated(..., simulator=...)`, `run_case(spec, simulator)`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from mus_hil.ports import Port
from mus_hil.protocol import Frame
from mus_hil.protocol import Protocol as BusProtocol
from mus_hil.rig import RigConfig


@dataclass(frozen=True)
class SimOverrides:
    """Departures of the simulated arm from the rig's truth, for robustness experiments."""

    friction_scale: float = 1.0
    payload_scale: float = 1.0                  # mass of the last link
    torque_noise_scale: float = 1.0
    external_torque: Callable[[float], Sequence[float]] | None = None   # joint side, N·m, vs sim time
    substeps: int | None = None                 # plant integration steps per cycle (None: the plant's default)
    # Lockstep: each command takes effect this long after its SYNC (the previous one acts until then),
    # as a realtime loop's SYNC -> command latency makes it; 0: at the SYNC, the lockstep semantics.
    command_delay_s: float = 0.0


# Environment switch of a simulator's compiled code: "1" always where it can, "0" never, unset: where
# it pays (campaigns, realtime runs).
COMPILE_SWITCH = "MUS_HIL_COMPILED"

class SimulatedArm(Protocol):
    """Every joint module of a rig, simulated: reacts to frames and to time (a DirectLink node)."""

    sim_time: float
    plant: Any                          # its physics (the bench times the plant's step alone)

    def boot(self, now: float) -> list[Frame]: ...
    def handle(self, frame: Frame, now: float) -> list[Frame]: ...
    def tick(self, now: float) -> list[Frame]: ...


class ServedArm(Protocol):
    """A simulated arm serving a bus in a thread of this process."""

    error: BaseException | None         # what stopped it early, if anything

    def stop(self) -> None:
        """Stop serving and wait (bounded) for the thread to end."""
        ...


class Simulator(Protocol):
    """What the composition commands need from a simulator implementation."""

    def arm(self, rig: RigConfig, protocol: BusProtocol, mode: str,
            overrides: SimOverrides | None = None) -> SimulatedArm:
        """The rig's modules in `mode` (lockstep | realtime), with the experiment's overrides."""
        ...

    def serve(self, port: Port, arm: SimulatedArm) -> ServedArm:
        """Run `arm` on `port` in a thread (receive, react, send; tick when idle)."""
        ...

    def expect_many_runs(self) -> None:
        """This process is about to run many cases (a campaign): start-up costs that pay off over them
        (compiling the plant) are worth it from now on."""
        ...

    def program(self) -> list[str]:
        """Interpreter arguments that run the simulator as a program of its own (`--bus`, `--mode`,
        `--rig` follow; it prints a ready line `firmware-sim: ...`)."""
        ...
