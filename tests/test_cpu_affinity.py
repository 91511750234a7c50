"""one_cpu(): the lockstep pair of threads shares one CPU, and the caller's affinity comes back."""

from __future__ import annotations

import os
import threading

import pytest

from mus_hil.cpu_affinity import current_cpu, one_cpu

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")


def test_threads_started_inside_share_the_cpu_and_affinity_is_restored():
    before = os.sched_getaffinity(0)
    seen = {}
    with one_cpu() as cpu:
        assert cpu in before
        if len(before) > 1:
            assert os.sched_getaffinity(0) == {cpu}
        thread = threading.Thread(target=lambda: seen.setdefault("mask", os.sched_getaffinity(0)))
        thread.start()
        thread.join()
    assert seen["mask"] == ({cpu} if len(before) > 1 else before)
    assert os.sched_getaffinity(0) == before


def test_current_cpu_is_an_allowed_cpu():
    assert current_cpu() in os.sched_getaffinity(0)
