"""`--junit FILE` on check, resim and experiment: JUnit XML as CI systems read it."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from conftest import REPO, cli
from recording_support import mus_hil, short_rig

from mus_hil.junit import Case, junit_xml


def read(path):
    root = ElementTree.parse(path).getroot()
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert int(suite.get("tests")) == len(cases)
    assert int(suite.get("failures")) == sum(c.find("failure") is not None for c in cases.values())
    return suite, cases


def test_the_xml_shape(tmp_path):
    text = junit_xml("s", [Case("a.b", "passes", time_s=0.5, output="fine"), Case("a.b", "fails", "it broke\nhere")])
    (tmp_path / "r.xml").write_bytes(text)
    suite, cases = read(tmp_path / "r.xml")
    assert suite.get("failures") == "1" and suite.get("time") == "0.500"
    assert cases["fails"].find("failure").get("message") == "it broke"
    assert cases["fails"].find("failure").text == "it broke\nhere"
    assert cases["passes"].find("system-out").text == "fine" and cases["passes"].get("classname") == "a.b"


def test_check_reports_each_node(tmp_path, bridge):
    sim = subprocess.Popen([sys.executable, "-m", "firmware_sim.cli", "--bus", bridge.spec],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert sim.stdout.readline().startswith("firmware-sim: nodes 1, 2")
        result = cli("check", "--bus", bridge.spec, "--junit", str(tmp_path / "ok.xml"), timeout=60)
    finally:
        sim.terminate()
        sim.communicate(timeout=10)
    assert result.returncode == 0, result.stderr
    suite, cases = read(tmp_path / "ok.xml")
    assert set(cases) == {"node 1", "node 2", "bus and link"} and suite.get("failures") == "0"
    assert "heartbeat PRE-OPERATIONAL" in cases["node 1"].find("system-out").text


def test_check_on_an_empty_bus_fails_both_nodes(tmp_path):
    result = cli("check", "--bus", "virtual:junit_nobody", "--listen", "0.3", "--junit", str(tmp_path / "no.xml"),
                 timeout=60)
    assert result.returncode == 1
    _, cases = read(tmp_path / "no.xml")
    assert "no heartbeat" in cases["node 1"].find("failure").get("message")
    assert "no heartbeat" in cases["node 2"].find("failure").get("message")
    assert cases["bus and link"].find("failure") is None


def test_resim_passes_on_its_own_log_and_fails_with_another_controller(tmp_path, capsys):
    log = tmp_path / "d.mcap"
    assert mus_hil(capsys, "demo", "--controller", "pd", "--mode", "direct", "--duration", "0.2", "--runs-dir",
                   "none", "--rig", str(short_rig(tmp_path / "rig")), "--record", str(log)).returncode == 0
    assert mus_hil(capsys, "resim", str(log), "--junit", str(tmp_path / "same.xml")).returncode == 0
    _, cases = read(tmp_path / "same.xml")
    assert cases["d.mcap"].find("failure") is None and cases["d.mcap"].get("classname") == "resim.pd"
    assert mus_hil(capsys, "resim", str(log), "--controller", "oracle", "--junit",
                   str(tmp_path / "other.xml")).returncode == 1
    _, cases = read(tmp_path / "other.xml")
    assert "commands differ" in cases["d.mcap"].find("failure").get("message")


def test_experiment_writes_one_case_per_run(tmp_path, capsys):
    result = mus_hil(capsys, "experiment", "table1", "--controllers", "pd,oracle", "--duration", "0.2", "--serial",
                     "--junit", str(tmp_path / "t1.xml"))
    assert result.returncode == 0, result.stderr
    suite, cases = read(tmp_path / "t1.xml")
    assert set(cases) == {"pd", "oracle"} and suite.get("failures") == "0"
    assert all(c.get("classname").startswith("experiment.table1.") for c in cases.values())
    assert float(suite.get("time")) > 0


def test_bench_exits_0_and_with_check_1_on_a_missed_target(monkeypatch, capsys):
    """Plain `bench` reports (exit 0 whatever it measured); `bench --check` gates on the targets."""
    import mus_hil.cli.bench as bench_cli
    from mus_hil.cli import main
    measured = {"targets": [{"figure": "direct_x_realtime", "met": False}, {"figure": "recorder", "met": True},
                            {"figure": "vcan", "met": None}]}
    monkeypatch.setattr(bench_cli, "run_bench", lambda *a, **k: measured)
    monkeypatch.setattr(bench_cli, "format_report", lambda result: "report")
    assert main(["bench", "--quick"]) == 0
    assert main(["bench", "--quick", "--check"]) == 1
    assert "target(s) missed: direct_x_realtime" in capsys.readouterr().err
    measured["targets"][0]["met"] = True
    assert main(["bench", "--quick", "--check"]) == 0
