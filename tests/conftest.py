"""Shared fixtures. Every test fails if it leaves a thread, child process or open bus behind."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from mus_hil.child_process import BridgeProcess
from mus_hil.protocol import Protocol
from mus_hil.rig import default_rig_path, load_rig, parse_rig

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig():
    """The packaged rig (a module may override it with a variant; `protocol` follows)."""
    return load_rig()


@pytest.fixture(scope="module")
def protocol(rig):
    """The protocol for the rig's nodes, from the packaged DBC."""
    return Protocol.load(None, rig.node_ids)


def rig_variant(*, last: bool = False, **replacements: str):
    """The packaged rig with a 0.5 s approach and text replacements (first match, or the last)."""
    text = default_rig_path().read_text().replace("approach_s = 1.5", "approach_s = 0.5")
    for old, new in replacements.items():
        assert old in text
        head, _, tail = text.rpartition(old) if last else ("", "", text)
        text = head + new + tail if last else text.replace(old, new, 1)
    return parse_rig(text, default_rig_path())


def _child_pids() -> set[int]:
    me = os.getpid()
    children = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == me and fields[0] != "Z":
            children.add(int(entry.name))
    return children


def _is_open_bus(o) -> bool:
    try:
        return isinstance(o, can.BusABC) and not getattr(o, "_is_shutdown", True)
    except RuntimeError:        # python canopen's placeholder network refuses every attribute
        return False
    except ReferenceError:      # a weak proxy (numba keeps some) whose object is gone
        return False


def _open_buses() -> list[can.BusABC]:
    gc.collect()
    return [o for o in gc.get_objects() if _is_open_bus(o)]


@pytest.fixture(autouse=True, scope="session")
def runs_dir_in_tmp(tmp_path_factory):
    """demo/run put each run in a run directory: keep the tests' runs out of the checkout."""
    os.environ["MUS_HIL_RUNS_DIR"] = str(tmp_path_factory.mktemp("runs"))


@pytest.fixture(autouse=True)
def no_leaks():
    """Fail a test that leaves a thread, a child process or an un-shut-down bus behind."""
    threads_before = set(threading.enumerate())
    children_before = _child_pids()
    buses_before = {id(b) for b in _open_buses()}
    yield
    deadline = time.monotonic() + 3.0
    while True:
        threads = [t for t in threading.enumerate() if t not in threads_before and t.is_alive()]
        children = _child_pids() - children_before
        if (not threads and not children) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    buses = [b for b in _open_buses() if id(b) not in buses_before]
    problems = []
    if threads:
        problems.append(f"threads left running: {[t.name for t in threads]}")
    if children:
        problems.append(f"child processes left running: {sorted(children)}")
    if buses:
        problems.append(f"buses not shut down: {[type(b).__name__ for b in buses]}")
        for bus in buses:
            bus.shutdown()
    if problems:
        pytest.fail("; ".join(problems))


def cli(*args: str, timeout: float = 120, check: bool = False) -> subprocess.CompletedProcess:
    """Run `mus-hil ARGS` in a subprocess of this interpreter."""
    result = subprocess.run([sys.executable, "-m", "mus_hil.cli", *args], capture_output=True, text=True,
                            timeout=timeout, cwd=REPO)
    if check and result.returncode != 0:
        raise AssertionError(f"mus-hil {' '.join(args)} exited {result.returncode}:\n{result.stderr}")
    return result


Bridge = BridgeProcess      # `mus-hil bridge --port 0`; `.spec` is what its clients pass to --bus


@pytest.fixture
def bridge():
    b = Bridge()
    yield b
    b.close()


def vcan_available() -> bool:
    return Path("/sys/class/net/vcan0").exists()


# A vcan test runs where vcan0 exists: in CI that is an emulated guest, 10-30x slower than the
# host, on a machine others may load -- the host's per-test limit (pyproject, 300 s) would cut
# a lockstep run of two processes short there.
VCAN_TEST_TIMEOUT_S = 1200


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("vcan") is not None and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(VCAN_TEST_TIMEOUT_S))
