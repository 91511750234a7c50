"""The experiments: direct and lockstep agree, the CLI writes the promised JSON, bad input is rejected."""

from __future__ import annotations

import json

from firmware_sim.simulator import SIMULATOR
from mus_hil.cli import main
from mus_hil.experiments.cases import RunSpec, run_case

KEYS = ("rms_error_rad", "rms_torque_nm", "max_error_rad", "integral_cost", "final_weights")


def test_direct_and_lockstep_give_the_same_numbers():
    direct = run_case(RunSpec("acd", mode="direct", duration=0.3, trace_every=1000), SIMULATOR)
    lockstep = run_case(RunSpec("acd", mode="lockstep", duration=0.3, trace_every=1000), SIMULATOR)
    assert direct["completed"] and lockstep["completed"]
    for key in KEYS:
        assert direct[key] == lockstep[key], key


def test_table1_cli_writes_every_field(tmp_path, capsys):
    out = tmp_path / "t1.json"
    code = main(["experiment", "table1", "--duration", "0.3", "--serial", "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    for name in ("acd", "nzs", "pd", "oracle"):
        c = data["controllers"][name]
        for key in ("rms_error_rad", "rms_torque_nm", "max_error_rad"):
            assert len(c[key]) == 2 and all(v > 0 for v in c[key])
        assert "integral_cost" in c and "weight_convergence_s" in c
    assert len(data["acd_vs_nzs_percent"]["rms_error_rad"]) == 2
    assert "acd vs nzs" in capsys.readouterr().out


def test_experiment_bad_input_exits_2(capsys):
    assert main(["experiment", "table1", "--controllers", "acd,nosuch"]) == 2
    assert "nosuch" in capsys.readouterr().err
    assert main(["experiment", "table1", "--critic-set", "no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err
    assert main(["experiment", "robustness", "--cases", "earthquake"]) == 2


def test_frame_loss_case_loses_frames_and_stays_bounded():
    """The robustness experiment's 1 % frame loss goes through mus_hil.fault_injection."""
    result = run_case(RunSpec("acd", case="frame_loss_1pct", mode="direct", duration=1.0, trace_every=1000,
                              frame_loss=0.01, frame_loss_seed=3), SIMULATOR)
    assert result["completed"], result["reason"]
    assert result["frames_dropped"] > 0
    assert max(result["rms_error_rad"]) < 5e-3
