"""`mus-hil bench`: every figure is there, with its reference and ratio, of a sane type.

Timing goals are never asserted (a shared machine is noisy): this runs the bench in a reduced form (short
runs, the rig's approach shortened) and checks the shape of what it reports.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from conftest import cli, vcan_available

from firmware_sim.simulator import SIMULATOR
from mus_hil.bench.machine import emulation
from mus_hil.bench.report import format_report
from mus_hil.bench.suite import BenchOptions, run_bench, run_vcan_bench
from mus_hil.bench.targets import TARGETS, Target, verdicts
from mus_hil.cli.bench import json_ready
from mus_hil.protocol import Protocol
from mus_hil.rig import load_rig

TINY = BenchOptions(codec_calls=50, repeats=1, control_duration=0.1, direct_duration=0.1, virtual_duration=0.1,
                    bridge_duration=0.1, vcan_duration=0.1, realtime_duration=0.1, recorded_realtime_duration=0.1,
                    busload_duration=0.1,
                    recorder_frames=2000, handoff_round_trips=50)

# Figures that must be measured on every machine, each with its reference and ratio.
ALWAYS = {
    "encode_us": ("encode_struct_us", "encode_vs_struct"),
    "decode_us": ("decode_struct_us", "decode_vs_struct"),
    "plant_step_us": ("plant_step_reference_us", "plant_step_share_of_cycle", "plant_step_python_us"),
    "direct_cycle_us": ("direct_x_realtime", "direct_vs_direct"),
    "floor_cycle_us": ("floor_plant_us", "floor_x_realtime", "direct_vs_floor"),
    "virtual_cycle_us": ("virtual_x_realtime", "virtual_vs_direct"),
    "bridge_cycle_us": ("bridge_x_realtime", "bridge_vs_direct"),
    "bare_latency_p50_us": ("bare_latency_p99_us", "bare_latency_max_us"),
    "recorder_reference_frames_per_s": (),
    "busload_percent": ("busload_reference_percent", "busload_vs_budget"),
    "busload_observed_percent": (),
    "encode_cantools_us": ("decode_cantools_us",),
    "virtual_bus_handoff_us": ("queue_handoff_us", "virtual_bus_vs_queue"),
}
# Figures that exist only where their part exists here (vcan0, the recorder, a realtime run
# that completes, the acd controller): a number, or None with the reason in the notes.
WHERE_AVAILABLE = {
    "vcan_x_realtime": "vcan_x_realtime", "vcan_cycle_us": "vcan_x_realtime", "vcan_vs_direct": "vcan_x_realtime",
    "latency_p50_us": "latency_p99_us", "latency_p99_us": "latency_p99_us", "latency_max_us": "latency_p99_us",
    "latency_added_percent": "latency_p99_us", "latency_added_us": "latency_p99_us",
    "recorder_frames_per_s": "recorder_frames_per_s", "recorder_drops": "recorder_frames_per_s",
    "recorder_vs_bare_writer": "recorder_frames_per_s", "acd_step_us": "acd_step_share_of_cycle",
    "nzs_step_us": "nzs_step_share_of_cycle",
    "realtime_sync_to_command_p99_us": "realtime_sync_to_command_p99_share",
    "realtime_sync_to_command_p99_share": "realtime_sync_to_command_p99_share",
    "realtime_miss_fraction": "realtime_miss_fraction",
    "recorded_realtime_drops": "recorded_realtime_drops",
    "recorded_realtime_miss_fraction": "recorded_realtime_miss_fraction",
    "recorded_realtime_deadline_misses": "recorded_realtime_miss_fraction",
}


def _positive_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0


@pytest.fixture(scope="module")
def result():
    rig = load_rig()
    rig = replace(rig, trajectory=replace(rig.trajectory, approach_s=0.5))
    return run_bench(rig, Protocol.load(None, rig.node_ids), TINY, SIMULATOR)


def test_every_always_measured_figure_has_reference_and_ratio(result):
    figures = result["figures"]
    for name, companions in ALWAYS.items():
        for key in (name, *companions):
            assert _positive_number(figures[key]), (key, figures.get(key))


def test_figures_that_depend_on_the_machine_are_numbers_or_explained(result):
    figures, notes = result["figures"], result["notes"]
    for key, note_key in WHERE_AVAILABLE.items():
        assert key in figures, key
        assert _positive_number(figures[key]) or (figures[key] is None and notes.get(note_key)), key


def test_the_recorded_realtime_run_offered_its_frames_and_recorded_its_own(result):
    figures = result["figures"]
    assert figures["recorded_realtime_offered"] > 0
    assert figures["recorded_realtime_achieved_frames_per_s"] > 0
    assert figures["recorded_realtime_run_frames"] > 0        # the run's own log has its frames


def test_control_step_for_every_registered_controller(result):
    from mus_hil.control import CONTROLLERS

    figures = result["figures"]
    assert set(figures["step_us"]) == set(CONTROLLERS)
    assert all(_positive_number(v) for v in figures["step_us"].values())
    assert set(figures["step_share_of_cycle"]) == set(CONTROLLERS)
    assert figures["step_reference_us"] == pytest.approx(1000.0)


def test_targets_are_listed_with_verdicts(result):
    assert [t["figure"] for t in result["targets"]] == [t.figure for t in TARGETS]
    for target in result["targets"]:
        assert target["met"] in (True, False, None)
        assert (target["met"] is None) == (target["value"] is None)
        # a target not measured says why
        assert target["value"] is not None or result["notes"].get(target["figure"]), target["figure"]


def test_every_target_figure_is_reported(result):
    report = format_report(result)
    for target in TARGETS:
        assert target.figure in result["figures"], target.figure
        assert target.figure in report


def test_a_target_is_checked_as_its_ratio_and_missing_figures_are_not_measured():
    at_least, at_most = Target("x", ">=", 30.0, "real time", ""), Target("y", "<=", 0.001, "cycles", "")
    assert at_least.met(30.0) and not at_least.met(29.9) and at_least.met(float("nan")) is None
    assert at_most.met(0.0) and not at_most.met(0.0011) and at_most.met(None) is None
    listed = verdicts({"direct_x_realtime": 31.0, "recorder_drops": 3}, parts="vcan")
    assert [(t["figure"], t["met"]) for t in listed] == [("direct_x_realtime", True), ("recorder_drops", False)]
    everything = verdicts({"direct_x_realtime": 12.0})
    assert len(everything) == len(TARGETS) and everything[0]["met"] is False
    assert all(t["met"] is None for t in everything[1:])


def test_the_documented_targets_table_is_the_codes():
    from conftest import REPO

    text = (REPO / "docs" / "performance.md").read_text()
    section = text.split("\n## Targets\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    assert rows == [f"| `{t.figure}` | {t.text} | {t.reference} | {t.means} |" for t in TARGETS]


def test_result_is_strict_json_with_the_machine(result):
    text = json.dumps(json_ready(result), allow_nan=False)
    data = json.loads(text)
    assert data["machine"]["cpus"] >= 1 and data["machine"]["python"]
    assert data["figures"]["busload_percent"] == pytest.approx(result["figures"]["busload_percent"])


def test_unwritable_json_path_fails_before_measuring(tmp_path):
    (tmp_path / "dir").mkdir()
    run = cli("bench", "--quick", "--json", str(tmp_path / "dir"), timeout=60)
    assert run.returncode == 2 and "is a directory" in run.stderr and "Traceback" not in run.stderr


def test_an_emulated_cpu_is_recognised_and_marked():
    assert emulation("QEMU TCG CPU version 2.5+") is not None
    assert emulation("AMD EPYC 7B13 64-Core Processor") is None
    assert emulation("QEMU Virtual CPU version 2.5+") is None        # KVM: hardware speed


def test_the_report_marks_emulated_figures(result):
    emulated = dict(result, machine=result["machine"] | {"emulated": "QEMU TCG (software CPU emulation)"})
    assert "EMULATED" in format_report(emulated)
    assert "EMULATED" not in format_report(dict(result, machine=result["machine"] | {"emulated": None}))


@pytest.mark.skipif(vcan_available(), reason="checks the message where vcan0 is missing")
def test_vcan_only_bench_without_vcan0_says_how_to_get_it():
    run = cli("bench", "--only", "vcan", timeout=60)
    assert run.returncode == 2 and ".ci/vcan-vm" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.vcan
@pytest.mark.skipif(not vcan_available(), reason="no vcan0 on this machine")
def test_vcan_only_bench_measures_lockstep_over_vcan0_beside_direct():
    rig = load_rig()
    rig = replace(rig, trajectory=replace(rig.trajectory, approach_s=0.5))
    result = run_vcan_bench(rig, Protocol.load(None, rig.node_ids), TINY, SIMULATOR)
    figures = result["figures"]
    assert result["parts"] == "vcan" and [t["figure"] for t in result["targets"]] == ["direct_x_realtime"]
    for key in ("direct_cycle_us", "vcan_cycle_us", "vcan_x_realtime", "vcan_vs_direct"):
        assert _positive_number(figures[key]), key
    assert result["emulated"] == (emulation() is not None)
    assert "lockstep vcan" in format_report(result)
