"""Control-law step per cycle for every registered controller, and the plant step per cycle."""

from __future__ import annotations

import os
import time

from mus_hil.bench.timing import ratio
from mus_hil.control import CONTROLLERS, make_controller
from mus_hil.control.base import Measurement
from mus_hil.errors import MusHilError
from mus_hil.protocol import Protocol
from mus_hil.rig import RigConfig
from mus_hil.runs import RunOptions, run_simulated
from mus_hil.session import CycleRecord, SessionObserver
from mus_hil.simulation import COMPILE_SWITCH, Simulator
from mus_hil.trajectory import Reference


class _Inputs(SessionObserver):
    """What a direct run fed its controller and sent to the plant, cycle by cycle."""

    def __init__(self) -> None:
        self.steps: list[tuple[float, Measurement, Reference]] = []
        self.torques: list[tuple[float, ...]] = []

    def on_cycle(self, record: CycleRecord) -> None:
        self.steps.append((record.time, record.measurement, record.reference))
        self.torques.append(record.torque)


def record_inputs(rig: RigConfig, protocol: Protocol, simulator: Simulator, duration: float) -> _Inputs:
    """Inputs from a direct run with the JTF-PD law (the approach and some tracking)."""
    inputs = _Inputs()
    result = run_simulated(rig, protocol, RunOptions(controller="pd", mode="direct", duration=duration, digest=False),
                           simulator=simulator, observer=inputs)
    if not result.completed:
        raise MusHilError(f"bench: input run did not complete: {result.reason}")
    return inputs


def _time_law(name: str, rig: RigConfig, steps, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        law = make_controller(name, rig)        # fresh state: adaptive laws learn as they go
        step = law.step
        started = time.perf_counter()
        for t, measurement, reference in steps:
            step(t, measurement, reference)
        best = min(best, (time.perf_counter() - started) / len(steps) * 1e6)
    return best


def bench_control(rig: RigConfig, inputs: _Inputs, repeats: int) -> dict[str, object]:
    """µs per control-law step on a recorded run's measurements, vs the cycle period."""
    period_us = rig.cycle_period * 1e6
    step_us = {name: _time_law(name, rig, inputs.steps, repeats) for name in sorted(CONTROLLERS)}
    return {"step_us": step_us, "step_reference": "cycle period", "step_reference_us": period_us,
            "step_share_of_cycle": {name: ratio(us, period_us) for name, us in step_us.items()},
            "step_cycles": len(inputs.steps)}


def bench_plant(rig: RigConfig, protocol: Protocol, simulator: Simulator, inputs: _Inputs,
                repeats: int) -> dict[str, object]:
    """µs per plant step (one cycle: all substeps) under the recorded torques, vs the cycle period:
    the plant as campaigns and realtime runs build it (compiled where the simulator can), and as a
    single lockstep or direct run builds it (the simulator's Python, no compile at start-up)."""
    period = rig.cycle_period
    python = _time_plant(rig, protocol, simulator, inputs, repeats, compiled="0")
    best = _time_plant(rig, protocol, simulator, inputs, repeats, compiled="1")
    return {"plant_step_us": best, "plant_step_reference_us": period * 1e6,
            "plant_step_share_of_cycle": ratio(best, period * 1e6), "plant_step_python_us": python,
            "plant_substeps": simulator.arm(rig, protocol, "lockstep").plant.params.substeps}


def _time_plant(rig: RigConfig, protocol: Protocol, simulator: Simulator, inputs: _Inputs, repeats: int,
                compiled: str) -> float:
    """Best µs per step over `repeats` fresh plants, with the simulator's compile switch set so."""
    previous = os.environ.get(COMPILE_SWITCH)
    os.environ[COMPILE_SWITCH] = compiled
    try:
        period = rig.cycle_period
        best = float("inf")
        for _ in range(repeats):
            step = simulator.arm(rig, protocol, "lockstep").plant.step
            started = time.perf_counter()
            for torque in inputs.torques:
                step(torque, period)
            best = min(best, (time.perf_counter() - started) / len(inputs.torques) * 1e6)
        return best
    finally:
        if previous is None:
            os.environ.pop(COMPILE_SWITCH, None)
        else:
            os.environ[COMPILE_SWITCH] = previous
