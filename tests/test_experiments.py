"""The experiments: direct and lockstep agree, the CLI writes the promised JSON, bad input is rejected."""

from __future__ import annotations

import json

from mus_hil.cli import main
from mus_hil.experiments.cases import RunSpec, run_case
from mus_hil.experiments.frame_loss import FrameDroppingPort

KEYS = ("rms_error_rad", "rms_torque_nm", "max_error_rad", "integral_cost", "final_weights")


def test_direct_and_lockstep_give_the_same_numbers():
    direct = run_case(RunSpec("acd", mode="direct", duration=0.3, trace_every=1000))
    lockstep = run_case(RunSpec("acd", mode="lockstep", duration=0.3, trace_every=1000))
    assert direct["completed"] and lockstep["completed"]
    for key in KEYS:
        assert direct[key] == lockstep[key], key


def test_table1_cli_writes_every_field(tmp_path, capsys):
    out = tmp_path / "t1.json"
    code = main(["experiment", "table1", "--duration", "0.3", "--jobs", "1", "--json", str(out)])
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


class _Loop:
    def __init__(self):
        self.sent = []
        self.inbox = []

    def send(self, frame):
        self.sent.append(frame)

    def recv(self, timeout):
        return self.inbox.pop(0) if self.inbox else None


def test_frame_dropper_is_seeded_and_drops_about_the_rate():
    from mus_hil.protocol.messages import Frame
    runs = []
    for _ in range(2):
        loop = _Loop()
        port = FrameDroppingPort(loop, 0.1, seed=4)
        for i in range(2000):
            port.send(Frame(0x80, b"", 0.0) if i % 2 else Frame(0x201, bytes(8), 0.0))
        runs.append(len(loop.sent))
    assert runs[0] == runs[1] and 1700 < runs[0] < 1900
