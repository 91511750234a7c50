"""The simulated command delay: a lockstep run in which each command acts a fraction of a period
after its SYNC, as a realtime loop's SYNC -> command latency makes it."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_sim.families import make_arm
from firmware_sim.simulator import SIMULATOR
from mus_hil.errors import ConfigError
from mus_hil.protocol import Protocol
from mus_hil.rig import load_rig
from mus_hil.runs import RunOptions, run_simulated
from mus_hil.simulation import SimOverrides


@pytest.fixture(scope="module")
def rig_and_protocol():
    rig = load_rig()
    return rig, Protocol.load(None, rig.node_ids)


def _run(rig, protocol, delay: float, controller: str = "pd", duration: float = 1.0):
    return run_simulated(rig, protocol, RunOptions(controller=controller, mode="direct", duration=duration),
                         simulator=SIMULATOR, overrides=SimOverrides(command_delay_s=delay))


def test_a_delayed_command_changes_the_run_and_stays_deterministic(rig_and_protocol):
    rig, protocol = rig_and_protocol
    plain = _run(rig, protocol, 0.0)
    delayed = [_run(rig, protocol, 0.4 * rig.cycle_period) for _ in range(2)]
    assert plain.completed and all(r.completed for r in delayed)
    assert delayed[0].digest == delayed[1].digest != plain.digest
    assert delayed[0].digest and plain.digest


def test_the_command_delay_acts_on_the_plant_as_the_held_command_then_the_new_one(rig_and_protocol):
    """Over a period the plant gets the previous command for the delay, then the new one."""
    rig, protocol = rig_and_protocol
    delay = 0.3 * rig.cycle_period
    arm = make_arm(rig, protocol, "lockstep", SimOverrides(command_delay_s=delay))
    seen = []
    arm.physics.integrate = lambda dt, torques, locked: seen.append((dt, list(torques)))
    for module_torques in ([0.1, -0.2], [0.3, 0.4], [-0.5, 0.6]):
        for module, torque in zip(arm._modules, module_torques):
            module.applied_torque = lambda torque=torque: torque
        arm._integrate(rig.cycle_period)
    assert [dt for dt, _ in seen] == pytest.approx([delay, rig.cycle_period - delay] * 3)
    held = [t for _, t in seen[0::2]]
    new = [t for _, t in seen[1::2]]
    assert new == [[0.1, -0.2], [0.3, 0.4], [-0.5, 0.6]]
    assert held == [[0.1, -0.2], [0.1, -0.2], [0.3, 0.4]]      # the first period has no earlier command


@pytest.mark.parametrize("delay, mode, family", [(-1e-4, "lockstep", None), (1e-3, "lockstep", None),
                                                 (2e-3, "lockstep", None), (4e-4, "realtime", None),
                                                 (4e-4, "lockstep", "cia402")])
def test_a_command_delay_is_refused_where_it_is_not_simulated(rig_and_protocol, delay, mode, family):
    rig, protocol = rig_and_protocol
    if family is not None:
        rig = load_rig(Path(__file__).resolve().parents[1] / "mus_hil" / "rigs" / f"{family}-2dof.toml")
    with pytest.raises(ConfigError, match="command delay"):
        make_arm(rig, protocol, mode, SimOverrides(command_delay_s=delay))


def _sweep_script():
    import importlib.util
    path = Path(__file__).resolve().parents[1] / "scripts" / "delay_margin_sweep.py"
    spec = importlib.util.spec_from_file_location("delay_margin_sweep", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_margin_sweep_bisects_to_the_last_delay_that_completes(rig_and_protocol, monkeypatch):
    from types import SimpleNamespace
    sweep = _sweep_script()
    asked = []

    def fake_run(rig, protocol, law, fraction, duration):
        asked.append(fraction)
        return SimpleNamespace(completed=fraction < 0.3, reason=f"stopped at {fraction}")
    monkeypatch.setattr(sweep, "run", fake_run)
    ok, result, bad, reason = sweep.margin(*rig_and_protocol, "acd", 1.0, 0.02)
    assert ok < 0.3 <= bad and bad - ok <= 0.02 and result.completed and reason == f"stopped at {bad}"
    assert asked[:2] == [0.0, 0.99] and len(asked) <= 9


def test_the_margin_sweep_sets_one_controller_key(rig_and_protocol):
    sweep = _sweep_script()
    rig, _ = rig_and_protocol
    changed = sweep.with_setting("acd", "filter_lambda", sweep.parse_value("100:100"))
    assert changed.controller["acd"]["filter_lambda"] == [100.0, 100.0]
    assert rig.controller["acd"]["filter_lambda"] == [200.0, 200.0]          # the rig itself untouched
    assert changed.controller["nzs"] == rig.controller["nzs"]
