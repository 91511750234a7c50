"""nzs-et, the event-triggered NZS baseline: its trigger, the held command, the ET-critic update,
its logs (report, exact resim), its Table 1 row and the event-triggered bus load."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest
from recording_support import mus_hil, short_rig

from mus_hil.cli import main
from mus_hil.control import make_controller
from mus_hil.control.base import Measurement
from mus_hil.control.event_trigger import EventTrigger, policy_lipschitz, threshold_gain
from mus_hil.errors import ConfigError
from mus_hil.protocol import Protocol
from mus_hil.protocol.busload import bus_load
from mus_hil.rig import load_rig
from mus_hil.trajectory import Reference

RIG = load_rig()
REFERENCE = Reference(position=(0.1, -0.2), velocity=(0.5, -0.3), acceleration=(-1.0, 0.8))


def rig_with(**values):
    controller = {k: dict(v) for k, v in RIG.controller.items()}
    controller.setdefault("nzs-et", {}).update(values)
    return dataclasses.replace(RIG, controller=controller)


def near(offset: float) -> Measurement:
    """A measurement `offset` rad/s of critic input away from the reference on joint 1."""
    return Measurement((0.1, -0.2), (0.5 + offset, -0.3), (4.0, -1.2))


def test_trigger_fires_on_the_gap_and_respects_the_minimum_interval():
    trigger = EventTrigger(sigma=0.25, floor=0.01, min_interval_s=0.002)
    z = np.array([0.1, 0.0])
    assert trigger.due(0.0, z)                           # the first cycle is an event
    assert trigger.fire(0.0, z, 0.001) == 0.001 and trigger.events == 1
    # threshold sqrt(0.25 |z|^2 + eps^2) at the current z: a gap of 0.02 at |z| = 0.08 is under 0.0412
    assert not trigger.due(0.003, np.array([0.08, 0.0]))
    assert trigger.threshold == pytest.approx(np.sqrt(0.25 * 0.08 ** 2 + 0.01 ** 2))
    far = np.array([0.02, 0.0])                           # gap 0.08 > 0.0141
    assert not trigger.due(0.001, far)                    # ... but only 1 ms after the event
    assert trigger.due(0.002, far)
    assert trigger.fire(0.002, far, 0.001) == pytest.approx(0.002) and trigger.events == 2
    # near zero error only the floor counts: a gap under eps never fires (no Zeno chattering)
    assert not trigger.due(1.0, far + np.array([0.009, 0.0]))


def test_threshold_gain_and_lipschitz_estimate():
    assert threshold_gain(0.5, np.array([1.0, 2.0]), np.array([0.5, 0.97]), 2.0) == pytest.approx(
        0.75 * 1.0 / (4.0 * 0.97))
    k = np.array([[1.0, 0.3], [0.0, 2.0]])
    samples = np.array([[0.1, -0.1], [0.0, 0.2]])
    assert policy_lipschitz(lambda z: -k @ z, samples, 1e-4) == pytest.approx(np.linalg.norm(k, 2))


def test_the_command_is_held_between_events_and_the_critic_learns_only_at_events():
    law = make_controller("nzs-et", RIG)
    first = law.step(0.0, near(0.05), REFERENCE)
    assert first.internals["event"] is True and first.internals["events"] == 1
    weights = list(first.internals["critic_weights"])
    # a small change of the input, other joint torque and acceleration: still the held command
    moved = Measurement((0.1, -0.2), (0.54, -0.3), (4.5, -1.0))
    held = law.step(0.001, moved, Reference((0.1, -0.2), (0.5, -0.3), (2.0, 0.0)))
    assert held.internals["event"] is False and held.torque == first.torque
    assert held.internals["critic_weights"] == weights
    assert held.internals["trigger_gap"] < held.internals["trigger_threshold"]
    # a sign change of the error is far beyond the threshold: an event, a new command, a critic step
    fired = law.step(0.002, near(-0.05), REFERENCE)
    assert fired.internals["event"] is True and fired.internals["events"] == 2
    assert fired.torque != first.torque and fired.internals["critic_weights"] != weights


def test_critic_hold_keeps_the_compensation_live():
    law = make_controller("nzs-et", rig_with(hold="critic"))
    first = law.step(0.0, near(0.05), REFERENCE)
    other_torque = Measurement((0.1, -0.2), (0.55, -0.3), (5.0, -1.2))
    held = law.step(0.001, other_torque, REFERENCE)
    assert held.internals["event"] is False and held.internals["u3"] == first.internals["u3"]
    assert held.internals["u1"] != first.internals["u1"]       # measured joint torque, every cycle


def test_a_floor_beyond_any_error_gives_one_event_only():
    law = make_controller("nzs-et", rig_with(threshold_floor=1e6))
    outputs = [law.step(0.001 * k, near(0.05 * (-1) ** k), REFERENCE) for k in range(20)]
    assert [o.internals["events"] for o in outputs] == [1] * 20
    assert len({o.torque for o in outputs}) == 1


@pytest.mark.parametrize("values, match", [({"hold": "sometimes"}, "hold"),
                                           ({"threshold_margin": 1.5}, "threshold_margin"),
                                           ({"threshold_floor": -1.0}, "threshold_floor"),
                                           ({"no_such_key": 1}, "no_such_key")])
def test_bad_trigger_settings_are_config_errors(values, match):
    with pytest.raises(ConfigError, match=match):
        make_controller("nzs-et", rig_with(**values))


def test_measured_zdot_is_refused():
    controller = {k: dict(v) for k, v in RIG.controller.items()}
    controller["nzs"]["zdot"] = "measured"
    with pytest.raises(ConfigError, match="zdot"):
        make_controller("nzs-et", dataclasses.replace(RIG, controller=controller))


@pytest.fixture(scope="module")
def et_log(tmp_path_factory):
    directory = tmp_path_factory.mktemp("nzs_et")
    rig = short_rig(directory)
    code = main(["demo", "--rig", str(rig), "--controller", "nzs-et", "--bus", f"virtual:et_{os.getpid()}",
                 "--duration", "0.5", "--runs-dir", "none", "--record", str(directory / "et.mcap"),
                 "--json", str(directory / "live.json")])
    assert code == 0
    return directory / "et.mcap", json.loads((directory / "live.json").read_text())


def test_nzs_et_log_resimulates_exactly_and_reports_the_live_numbers(tmp_path, et_log, capsys):
    path, live = et_log
    result = mus_hil(capsys, "resim", str(path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "exact match" in result.stdout
    report = mus_hil(capsys, "report", str(path), "--json", str(tmp_path / "report.json"))
    assert report.returncode == 0, report.stderr
    data = json.loads((tmp_path / "report.json").read_text())
    assert {k: data[k] for k in live} == live and data["matches_live"] is True


def test_table1_has_the_event_triggered_row_and_the_papers_comparison(tmp_path, capsys):
    out = tmp_path / "t1.json"
    code = main(["experiment", "table1", "--duration", "0.5", "--serial", "--controllers", "nzs-et,acd",
                 "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    et = data["controllers"]["nzs-et"]["event_trigger"]
    assert 0 < et["events"] < et["cycles"] and et["command_frames"] == 2 * et["cycles"]
    assert et["command_frames_saved"] == 2 * (et["cycles"] - et["events"])
    assert et["triggers_per_s"] == pytest.approx(et["events"] / (et["cycles"] * RIG.cycle_period))
    assert len(data["acd_vs_nzs_et_percent"]["rms_error_rad"]) == 2
    printed = capsys.readouterr().out
    assert "acd vs nzs-et (measured)" in printed and "triggers/s" in printed


def test_event_triggered_bus_load():
    database = Protocol.load(None, (1, 2)).database
    full = {m.name: m for m in bus_load(database, 1000.0)}
    et = {m.name: m for m in bus_load(database, 1000.0, command_rate_hz=400.0)}
    assert et["JointCommand_1"].rate_hz == 400.0 and et["JointCommand_2"].percent == pytest.approx(
        0.4 * full["JointCommand_2"].percent)
    assert et["JointState_1"] == full["JointState_1"] and et["SYNC"] == full["SYNC"]


def test_busload_command_rate_option(capsys):
    result = mus_hil(capsys, "busload", "--command-rate", "500")
    assert result.returncode == 0 and "commands at 500 Hz per node" in result.stdout
    assert mus_hil(capsys, "busload", "--command-rate", "2000").returncode == 2


def test_interval_critic_step_scales_the_update_with_the_held_time():
    changes = {}
    for step in ("cycle", "interval"):
        law = make_controller("nzs-et", rig_with(critic_step=step))
        law.step(0.0, near(0.05), REFERENCE)
        before = np.array(law.weights)
        for k in range(1, 5):
            assert law.step(0.001 * k, near(0.05), REFERENCE).internals["event"] is False
        assert law.step(0.005, near(-0.05), REFERENCE).internals["event"] is True
        changes[step] = np.linalg.norm(law.weights - before)
    assert changes["interval"] == pytest.approx(5 * changes["cycle"], rel=1e-6)
