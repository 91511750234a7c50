"""Campaigns on Dask and the coupling map: the LQ limit's numerics, the map's noise floor, results
identical to a serial run, a resumable cache, a lost worker retried, and bad input refused."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

from firmware_sim.simulator import SIMULATOR
from mus_hil.cli import main
from mus_hil.experiments import coupling_map
from mus_hil.experiments.campaign import Engine, run_campaign
from mus_hil.experiments.case_cache import CaseCache
from mus_hil.experiments.cases import RunSpec
from mus_hil.experiments.lq_game import cost_ratio, nash_gains, riccati, team_gains

Q, R = np.ones(2), np.full(2, 0.97)


@pytest.fixture(autouse=True, scope="module")
def dask_process_helpers():
    """Start the interpreter-lifetime helpers of a first local cluster before the leak check's snapshot:
    Dask's offload thread and multiprocessing's resource tracker stay for the interpreter's life by
    design; every cluster's scheduler, nannies and workers must still be gone after each test."""
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.submit(abs, -1).result()
    yield
B_COUPLED = np.array([[850.0, -140.0], [-140.0, 1400.0]])     # symmetric, κ well above the rig's


def lyapunov_nash(b, q, r, r_cross, iterations=500):
    """Reference: the Lyapunov iteration for the feedback Nash gains (converges for moderate r_cross)."""
    n = len(q)
    cost_r = np.tile(r_cross, (n, 1))
    np.fill_diagonal(cost_r, r)
    k = 0.5 * np.eye(n)
    for _ in range(iterations):
        a = -b @ k
        new = np.empty_like(k)
        for i in range(n):
            qi = np.zeros((n, n))
            qi[i, i] = q[i]
            extra = sum(cost_r[i, j] * np.outer(k[j], k[j]) for j in range(n))
            new[i] = b[:, i] @ solve_continuous_lyapunov(a.T, -(qi + extra)) / r[i]
        if np.allclose(new, k, rtol=0, atol=1e-13):
            return new
        k = new
    raise AssertionError("reference iteration did not converge")


def test_riccati_matches_scipy():
    a = np.array([[0.0, 1.0], [-2.0, -0.3]])
    b = np.array([[0.0], [1.5]])
    q = np.diag([2.0, 0.5])
    r = np.array([[0.7]])
    assert np.allclose(riccati(a, b, q, r), solve_continuous_are(a, b, q, r), rtol=1e-10, atol=1e-12)


def test_decoupled_games_coincide_and_coupling_makes_nash_worse():
    ratio = cost_ratio(np.diag([900.0, 1300.0]), Q, R, R)
    assert ratio == pytest.approx((1.0, 1.0), abs=1e-10)
    low, high = cost_ratio(B_COUPLED, Q, R, R)
    assert 1.0 < low <= high < 1.5
    assert np.allclose(nash_gains(B_COUPLED, Q, R, R), lyapunov_nash(B_COUPLED, Q, R, R), atol=1e-9)
    assert np.allclose(team_gains(B_COUPLED, Q, R), np.diag(1 / np.sqrt(R)), atol=1e-9)   # B symmetric: K = R^-1/2


def test_no_nash_feedback_is_reported_as_none():
    """A large price on the other player's effort: the best responses run away, no equilibrium."""
    assert cost_ratio(B_COUPLED, Q, R, 10 * R) is None


def _fake(spec: RunSpec, cost: float, error: float, completed: bool = True) -> dict:
    return {"integral_cost": cost, "rms_error_rad": [error, error], "completed": completed,
            "reason": "run complete" if completed else "critic diverged"}


GRID = coupling_map.Grid(betas=(0.0,), payloads=(1.0,), frequencies=(0.5,), cross_ratios=(1.0,), seeds=(1, 2),
                         duration=0.2)


def _summary(results):
    specs = coupling_map.map_specs(GRID, mode="direct", rig_path=None, dbc_path=None, controller_settings={})
    lq = {(0.0, 1.0, 1.0): {"kappa_design": 0.1, "kappa_arm": 0.1, "ratio_design": None, "ratio_arm": None}}
    return coupling_map.summarise(specs, [results(s) for s in specs], GRID, mode="direct", rig="rig",
                                  controller_settings={}, lq=lq)


def test_map_difference_and_noise_floor():
    """acd vs nzs: mean over seeds; floor = largest seed departure from it + the integration's change."""
    costs = {("acd", 1, None): 0.98, ("acd", 2, None): 0.96, ("acd", 1, coupling_map.CHECK_SUBSTEPS): 0.985,
             ("nzs", 1, None): 1.0, ("nzs", 2, None): 1.0, ("nzs", 1, coupling_map.CHECK_SUBSTEPS): 1.0}

    def result(spec):
        return _fake(spec, costs.get((spec.controller, spec.seed, spec.substeps), 2.0), 1e-3)

    data = _summary(result)
    d = data["cells"][0]["acd_vs_nzs"]["team_cost_j"]
    assert d["per_seed"] == pytest.approx([-2.0, -4.0])
    assert d["percent"] == pytest.approx(-3.0)
    assert d["substep_change"] == pytest.approx(0.5)
    assert d["noise_floor"] == pytest.approx(1.0 + 0.5)
    assert d["beyond_floor"] is True
    assert data["beyond_floor"]["team_cost_j"] == {"cells": 1, "acd_better": 1, "best_percent": pytest.approx(-3.0)}
    e = data["cells"][0]["acd_vs_nzs"]["rms_error"]
    assert e["percent"] == pytest.approx(0.0) and e["beyond_floor"] is False


def test_map_cell_with_a_stopped_run_has_no_difference():
    data = _summary(lambda spec: _fake(spec, 1.0, 1e-3, completed=not (spec.controller == "nzs" and spec.seed == 2)))
    cell = data["cells"][0]
    assert cell["acd_vs_nzs"]["team_cost_j"]["percent"] is None
    assert cell["controllers"]["nzs"]["stopped"] == ["critic diverged"]
    assert "nzs stopped" in coupling_map.format_table(data)


def test_map_cells_use_the_coupled_design_beta_and_cross_weights():
    grid = coupling_map.Grid(betas=(0.25,), payloads=(2.0,), frequencies=(1.5,), cross_ratios=(10.0,), seeds=(3,),
                             duration=1.0)
    specs = coupling_map.map_specs(grid, mode="direct", rig_path=None, dbc_path=None, controller_settings={})
    assert len(specs) == grid.runs() == 6
    assert {s.controller for s in specs} == set(coupling_map.CONTROLLERS)
    assert {s.substeps for s in specs} == {None, coupling_map.CHECK_SUBSTEPS}
    for s in specs:
        assert s.payload_scale == 2.0 and s.frequency == 1.5 and s.seed == 3
        for name in ("acd", "nzs"):
            c = s.controller_settings[name]
            assert c["design_model"] == "coupled" and c["basis"] == "quadratic" and c["jtf_weight"] == 0.25
            assert c["r_cross"] == pytest.approx([9.7, 9.7])


MAP_ARGS = ["experiment", "map", "--beta", "0", "--payload", "2", "--frequency", "1", "--cross", "1",
            "--seeds", "1", "--duration", "0.2"]


def _map(tmp_path, capsys, name: str, *extra: str) -> tuple[dict, str]:
    out = tmp_path / f"{name}.json"
    assert main([*MAP_ARGS, "--json", str(out), *extra]) == 0
    return json.loads(out.read_text()), capsys.readouterr().err


def test_map_on_dask_equals_serial_and_a_rerun_uses_the_cache(tmp_path, capsys):
    dask_cache, serial_cache = str(tmp_path / "dask"), str(tmp_path / "serial")
    on_dask, err = _map(tmp_path, capsys, "dask", "--workers", "2", "--cache", dask_cache,
                        "--plots", str(tmp_path / "plots"))
    assert "local Dask cluster, 2 workers" in err and "6 computed, 0 cached" in err
    serial, err = _map(tmp_path, capsys, "serial", "--serial", "--cache", serial_cache)
    assert "6 computed" in err
    assert on_dask["cells"] == serial["cells"]
    assert all(c["controllers"][n]["team_cost_j"] > 0 for c in serial["cells"] for n in coupling_map.CONTROLLERS)
    again, err = _map(tmp_path, capsys, "again", "--serial", "--cache", dask_cache)
    assert "0 computed, 6 cached" in err
    assert again["cells"] == serial["cells"]
    assert sorted(os.path.basename(p) for p in on_dask["plots"]) == sorted(
        name for name, _, _ in __import__("mus_hil.experiments.map_plots", fromlist=["FIGURES"]).FIGURES)


def test_cache_key_changes_with_the_run_and_a_broken_file_runs_again(tmp_path):
    cache = CaseCache(tmp_path)
    a, b = RunSpec("acd", duration=0.2), RunSpec("acd", duration=0.3)
    assert cache.key(a) != cache.key(b) and cache.key(a) == CaseCache(tmp_path).key(a)
    cache.store(a, {"x": 1.5})
    assert cache.load(a) == {"x": 1.5} and cache.load(b) is None
    (tmp_path / f"{cache.key(a)}.json").write_text("{half")
    assert cache.load(a) is None


def test_a_worker_lost_mid_campaign_is_retried(tmp_path):
    """SIGKILL one of two workers when the first run finishes: every run still completes, same numbers."""
    from distributed import LocalCluster

    specs = [RunSpec(c, duration=0.4, seed=s, trace_every=10 ** 9) for s in (1, 2, 3) for c in ("acd", "nzs")]
    serial = run_campaign(specs, SIMULATOR, Engine(serial=True)).results
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        pids = [nanny.pid for nanny in cluster.workers.values()]
        killed: list[int] = []

        def kill_one(spec, result):
            if not killed:
                killed.append(pids[0])
                os.kill(pids[0], signal.SIGKILL)

        run = run_campaign(specs, SIMULATOR, Engine(scheduler=cluster.scheduler_address), on_result=kill_one)
    assert killed
    for mine, reference in zip(run.results, serial):
        assert mine["completed"] and mine["integral_cost"] == reference["integral_cost"]
        assert mine["rms_error_rad"] == reference["rms_error_rad"]


def test_robustness_on_dask_equals_serial(tmp_path, capsys):
    args = ["experiment", "robustness", "--controllers", "pd", "--cases", "nominal,payload_plus_50",
            "--duration", "0.2"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*args, "--workers", "2", "--json", str(a)]) == 0
    assert main([*args, "--serial", "--json", str(b)]) == 0
    capsys.readouterr()
    assert json.loads(a.read_text())["cases"] == json.loads(b.read_text())["cases"]


@pytest.mark.parametrize("extra, fragment", [
    (["--beta", "2"], "--beta"),
    (["--payload", "0"], "--payload"),
    (["--serial", "--workers", "2"], "--serial"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    (["--seeds", "x"], "--seeds"),
])
def test_map_bad_input_exits_2(tmp_path, capsys, extra, fragment):
    try:
        code = main([*MAP_ARGS, "--cache", str(tmp_path / "c"), *extra])
    except SystemExit as exc:        # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and "Traceback" not in err, err


def test_a_faster_trajectory_keeps_its_peak_velocity_below_the_limit():
    from mus_hil.experiments.cases import PEAK_VELOCITY_SHARE, at_frequency
    from mus_hil.rig import load_rig
    rig = load_rig()
    assert at_frequency(rig, 0.5).amplitude == rig.trajectory.amplitude
    fast = at_frequency(rig, 1.5)
    assert fast.frequency == (1.5, 1.5)
    for a, m in zip(fast.amplitude, rig.modules):
        assert 2 * np.pi * 1.5 * a == pytest.approx(PEAK_VELOCITY_SHARE * m.limits.velocity)
