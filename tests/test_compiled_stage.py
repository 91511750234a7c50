"""The compiled two-joint plant step (firmware_sim.compiled_stage) is the Python one, bit for bit."""

from __future__ import annotations

import math
import random
import sys

import pytest

from firmware_sim import compiled_stage
from firmware_sim.compiled_stage import two_joint_stages
from firmware_sim.friction_stage import sdirk_stages_2
from firmware_sim.plant import GAMMA
from firmware_sim.simulator import SIMULATOR
from mus_hil.protocol import Protocol
from mus_hil.rig import load_rig
from mus_hil.runs import RunOptions, run_simulated

pytest.importorskip("numba", reason="the `fast` extra (numba) is part of the dev install")


def _step_arguments(rng: random.Random) -> tuple:
    """One plant step as the plant poses it: SPD mass matrix, forces, friction with and without
    Stribeck and position ripple, velocities and accelerations from rest to fast, 1 ms or 50 µs."""
    m00, m11 = rng.uniform(0.02, 0.5), rng.uniform(0.005, 0.2)
    m01 = rng.uniform(-0.6, 0.6) * math.sqrt(m00 * m11)

    def friction() -> tuple[float, ...]:
        return (rng.uniform(0.0, 0.05), rng.uniform(0.0, 0.5), rng.choice((0.0, rng.uniform(0.0, 0.2))),
                rng.uniform(0.0, 50.0), rng.choice((0.0, rng.uniform(0.0, 0.02))), rng.choice((0.0, 6.0)))

    def velocity() -> float:
        return rng.choice((0.0, rng.uniform(-1e-3, 1e-3), rng.uniform(-3.0, 3.0)))
    h = rng.choice((1e-3, 5e-5))
    beta = GAMMA * h
    return (m00, m01, m01, m11, rng.uniform(-6.0, 6.0), rng.uniform(-6.0, 6.0), rng.uniform(-3.0, 3.0),
            rng.uniform(-3.0, 3.0), velocity(), velocity(), rng.uniform(-50.0, 50.0), rng.uniform(-50.0, 50.0),
            beta, h - beta, rng.uniform(5.0, 120.0), rng.uniform(5.0, 120.0), friction(), friction(),
            rng.choice((1e3, 1e4)))


@pytest.fixture
def compiled(monkeypatch):
    monkeypatch.setenv(compiled_stage.SWITCH, "1")
    solver = two_joint_stages()
    assert compiled_stage.is_compiled(solver)
    return solver


def test_only_a_process_that_runs_many_cycles_pays_for_compiling(monkeypatch):
    monkeypatch.delenv(compiled_stage.SWITCH, raising=False)
    monkeypatch.setitem(compiled_stage._state, "preferred", False)
    assert two_joint_stages() is sdirk_stages_2          # one run: numba's import costs more than it saves
    compiled_stage.prefer_compiled()
    assert compiled_stage.is_compiled(two_joint_stages())
    monkeypatch.setenv(compiled_stage.SWITCH, "0")
    assert two_joint_stages() is sdirk_stages_2


def test_a_numba_that_cannot_compile_leaves_the_python_step(monkeypatch, capsys):
    class Broken:
        @staticmethod
        def njit(**_):
            raise RuntimeError("LLVM ERROR: no target")
    monkeypatch.setitem(sys.modules, "numba", Broken)
    assert compiled_stage._compile() is sdirk_stages_2
    assert "compiled plant step is unavailable (RuntimeError: LLVM ERROR: no target); using Python" in \
        capsys.readouterr().err


def test_the_compiled_step_gives_the_python_steps_bits(compiled):
    rng = random.Random(11)
    for _ in range(5000):
        args = _step_arguments(rng)
        assert tuple(compiled(*args)) == sdirk_stages_2(*args), args


def test_a_run_has_the_same_digest_compiled_and_in_python(compiled, monkeypatch):
    rig = load_rig()
    protocol = Protocol.load(rig.dbc_path(None), rig.node_ids)
    options = RunOptions(controller="acd", mode="direct", duration=1.0)
    plant = SIMULATOR.arm(rig, protocol, "lockstep").plant
    assert plant._stages_2 is compiled
    fast = run_simulated(rig, protocol, options, simulator=SIMULATOR)
    monkeypatch.setenv(compiled_stage.SWITCH, "0")
    assert SIMULATOR.arm(rig, protocol, "lockstep").plant._stages_2 is sdirk_stages_2
    python = run_simulated(rig, protocol, options, simulator=SIMULATOR)
    assert fast.completed and python.completed
    assert fast.digest == python.digest and fast.digest
