"""What users expect of a command-line program: --version, shell completion, the demo's default."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from conftest import REPO
from recording_support import mus_hil

from mus_hil.cli import build_parser
from mus_hil.shell_completion import bash_script, zsh_script
from mus_hil.version import package_version


@pytest.mark.parametrize("module, program", [("mus_hil.cli", "mus-hil"), ("firmware_sim.cli", "firmware-sim")])
def test_version_on_both_programs(module, program):
    result = subprocess.run([sys.executable, "-m", module, "--version"], cwd=REPO, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"{program} {package_version()}"
    assert package_version()[0].isdigit()


BASH_CASES = [
    (["mus-hil", "de"], {"demo"}),
    (["mus-hil", "demo", "--contr"], {"--controller"}),
    (["mus-hil", "demo", "--controller", "a"], {"acd"}),
    (["mus-hil", "experiment", "t"], {"table1"}),
    (["mus-hil", "experiment", "table1", "--mo"], {"--mode"}),
    (["mus-hil", "experiment", "table1", "--mode", ""], {"direct", "lockstep"}),
    (["mus-hil", "--compl"], {"--completion"}),
    (["mus-hil", "--completion", ""], {"bash", "zsh"}),
]


def _completions(shell_code: str, shell: str) -> str:
    result = subprocess.run([shell, "-c", shell_code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout


@pytest.mark.skipif(shutil.which("bash") is None, reason="no bash")
@pytest.mark.parametrize("words, expected", BASH_CASES)
def test_bash_completion_from_the_parser(tmp_path, words, expected):
    script = tmp_path / "mus-hil.bash"
    script.write_text(bash_script("mus-hil", build_parser()))
    quoted = " ".join(f"'{w}'" for w in words)
    code = (f"source {script}; COMP_WORDS=({quoted}); COMP_CWORD={len(words) - 1}; _mus_hil; "
            'printf "%s\\n" "${COMPREPLY[@]}"')
    assert set(_completions(code, "bash").split()) == expected


@pytest.mark.skipif(shutil.which("zsh") is None, reason="no zsh")
@pytest.mark.parametrize("words, expected", BASH_CASES)
def test_zsh_completion_from_the_parser(tmp_path, words, expected):
    script = tmp_path / "_mus-hil"
    script.write_text(zsh_script("mus-hil", build_parser()))
    quoted = " ".join(f"'{w}'" for w in words)
    # compsys stand-ins: compadd prints the candidates matching the current word, as zsh would show.
    stubs = ('compdef() { :; }; _files() { :; }; '
             'compadd() { [[ "$1" == -- ]] && shift; for w in "$@"; do [[ "$w" == "${cur}"* ]] && print -r -- "$w"; '
             'done; return 0; }')
    code = f"{stubs}; source {script}; words=({quoted}); CURRENT={len(words)}; _mus_hil; true"
    assert set(_completions(code, "zsh").split()) == expected


def test_completion_option_prints_a_script_for_each_program():
    for module, function in (("mus_hil.cli", "_mus_hil"), ("firmware_sim.cli", "_firmware_sim")):
        for shell in ("bash", "zsh"):
            result = subprocess.run([sys.executable, "-m", module, "--completion", shell], cwd=REPO,
                                    capture_output=True, text=True, timeout=60)
            assert result.returncode == 0 and f"{function}()" in result.stdout, result.stderr
    syntax = subprocess.run(["bash", "-n"], input=bash_script("mus-hil", build_parser()), text=True,
                            capture_output=True)
    assert syntax.returncode == 0, syntax.stderr


def test_demo_runs_the_papers_controller_and_names_the_comparison(capsys):
    result = mus_hil(capsys, "demo", "--mode", "direct", "--duration", "0.05", "--runs-dir", "none")
    assert result.returncode == 0, result.stderr
    assert "controller acd," in result.stdout
    assert "timing (direct, SYNC from lockstep)" in result.stdout       # the run's mode, not the cycle's
    assert "mus-hil experiment table1" in result.stdout.strip().splitlines()[-1]
