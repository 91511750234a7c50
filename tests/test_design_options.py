"""Critic design options that let the games differ: the coupled design model ż = B̂(q) u3 with
the JTF weight β, and the cross-term (quadratic) basis, for acd and nzs alike."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.simulator import SIMULATOR
from mus_hil.control import make_controller
from mus_hil.control.base import Measurement
from mus_hil.control.critic import QuadraticBasis
from mus_hil.control.design_model import CoupledDesignModel, rotor_mass
from mus_hil.errors import ConfigError
from mus_hil.rig import default_rig_path, load_rig
from mus_hil.trajectory import Reference

RIG = load_rig()
MEASUREMENT = Measurement(position=(0.101, -0.198), velocity=(0.52, -0.31), joint_torque=(4.0, -1.2))
REFERENCE = Reference(position=(0.1, -0.2), velocity=(0.5, -0.3), acceleration=(-1.0, 0.8))


def rig_with(**values):
    controller = {k: dict(v) for k, v in RIG.controller.items()}
    for name in ("acd", "nzs"):
        controller[name].update(values)
    return dataclasses.replace(RIG, controller=controller)


def gain(law) -> np.ndarray:
    """K of u3 ≈ −K z near zero error."""
    columns = [-law.game.policy(law.weights @ law.basis.jacobian(e))[0] / 1e-5 for e in np.eye(2) * 1e-5]
    return np.array(columns).T


def test_quadratic_basis_jacobian_matches_finite_differences():
    basis = QuadraticBasis(3)
    z = np.array([0.3, -0.7, 1.1])
    assert basis.units == 6
    assert np.allclose(basis.activations(z), [z[0] * z[0], z[0] * z[1], z[0] * z[2], z[1] * z[1],
                                              z[1] * z[2], z[2] * z[2]])
    h = 1e-6
    numeric = np.array([(basis.activations(z + h * e) - basis.activations(z - h * e)) / (2 * h)
                        for e in np.eye(3)]).T
    assert np.allclose(basis.jacobian(z), numeric, atol=1e-8)


def test_coupled_design_model_with_and_without_joint_torque_feedback():
    nominal = [m.nominal for m in RIG.modules]
    rotors = rotor_mass(tuple(nominal))
    assert rotors[0, 1] == pytest.approx(nominal[1].rotor_inertia * nominal[1].coupling[0] * nominal[1].gear_ratio)
    full = CoupledDesignModel(RIG, jtf_weight=1.0)           # JTF cancels the link inertia
    g = np.array([m.input_gain for m in nominal])
    b = full.input_matrix([0.0, 0.0])
    assert np.allclose(np.diag(b), g, rtol=0.01) and full.coupling([0.0, 0.0]) < 0.01
    assert np.array_equal(full.input_matrix([0.5, 1.0]), b)
    none = CoupledDesignModel(RIG, jtf_weight=0.0)           # the link inertia in B̂(q)
    assert 0.1 < none.coupling([0.0, 0.0]) < 0.3
    assert not np.allclose(none.input_matrix([0.0, 0.0]), none.input_matrix([0.0, 1.5]))
    assert np.all(np.diag(none.input_matrix([0.0, 0.0])) < g)            # heavier: less acceleration per N·m


@pytest.mark.parametrize("rig_name", ["default", "mus_3dof"])
def test_the_cycles_plain_float_input_matrix_is_lapacks(rig_name):
    """input_matrix_rows (the per-cycle path, closed form for two joints) equals numpy's solve."""
    rig = load_rig(Path(default_rig_path()).with_name(f"{rig_name}.toml"))
    design = CoupledDesignModel(rig, jtf_weight=0.25)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-3.0, 3.0, len(rig.modules))
        expected = design.input_matrix(q)
        rows = np.array(design.input_matrix_rows(tuple(q))).reshape(expected.shape)
        assert np.allclose(rows, expected, rtol=1e-13, atol=1e-13 * np.abs(expected).max())
    assert CoupledDesignModel(rig, jtf_weight=1.0).input_matrix_rows(q) == \
        CoupledDesignModel(rig, jtf_weight=1.0).input_matrix(q).ravel().tolist()


def test_quadratic_basis_gives_the_lq_answer_and_coupling_separates_the_games():
    decoupled = {name: gain(make_controller(name, rig_with(basis="quadratic"))) for name in ("acd", "nzs")}
    lq = np.sqrt(1.0 / 0.97)                                  # √(q/r) for ż = g u
    for k in decoupled.values():
        assert np.allclose(k, lq * np.eye(2), atol=2e-3)
    coupled = rig_with(basis="quadratic", design_model="coupled", jtf_weight=0.0)
    acd, nzs = gain(make_controller("acd", coupled)), gain(make_controller("nzs", coupled))
    # the team optimum of ż = B̂u (B̂ symmetric) is K = R^-1/2 whatever the coupling; Nash is not
    assert np.allclose(acd, lq * np.eye(2), atol=2e-3)
    assert abs(nzs[0, 1]) > 0.02 and abs(nzs[1, 0]) > 0.02


def test_the_default_gaussian_centres_cannot_represent_coupling():
    law = make_controller("acd", RIG)
    h = 1e-4
    grad = lambda z: law.weights[0] @ law.basis.jacobian(z)  # noqa: E731
    mixed = (grad(np.array([0.0, h]))[0] - grad(np.array([0.0, -h]))[0]) / (2 * h)
    assert abs(mixed) < 1e-12 * abs(law.weights).max()


def test_jtf_weight_takes_the_joint_torque_out_of_u1():
    full = make_controller("nzs", RIG).step(0.0, MEASUREMENT, REFERENCE).internals["u1"]
    none = make_controller("nzs", rig_with(jtf_weight=0.0)).step(0.0, MEASUREMENT, REFERENCE).internals["u1"]
    gear = [m.nominal.gear_ratio for m in RIG.modules]
    assert np.allclose(np.subtract(full, none), np.divide(MEASUREMENT.joint_torque, gear), rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ["acd", "nzs", "nzs-et"])
def test_coupled_options_run_for_every_critic_law(name):
    law = make_controller(name, rig_with(basis="quadratic", design_model="coupled", jtf_weight=0.5))
    out = law.step(0.0, MEASUREMENT, REFERENCE)
    assert all(np.isfinite(out.torque)) and len(out.internals["critic_weights"]) == law.game.critics * 3


@pytest.mark.parametrize("values, match", [({"basis": "cubic"}, "basis"), ({"jtf_weight": 1.5}, "jtf_weight"),
                                           ({"design_model": "exact"}, "design_model")])
def test_bad_design_options_are_config_errors(values, match):
    with pytest.raises(ConfigError, match=match):
        make_controller("acd", rig_with(**values))


def test_substeps_reach_the_plant_and_bad_values_exit_2(capsys):
    from mus_hil.cli import main
    from mus_hil.experiments.cases import RunSpec, run_case
    base = run_case(RunSpec("pd", duration=0.1, trace_every=1000), SIMULATOR)
    finer = run_case(RunSpec("pd", duration=0.1, trace_every=1000, substeps=20), SIMULATOR)
    assert base["completed"] and finer["completed"]
    assert base["rms_error_rad"] != finer["rms_error_rad"]
    assert max(abs(a / b - 1) for a, b in zip(finer["rms_error_rad"], base["rms_error_rad"])) < 0.05
    with pytest.raises(SystemExit) as stop:
        main(["experiment", "variants", "--substeps", "0"])
    assert stop.value.code == 2 and "substeps" in capsys.readouterr().err
