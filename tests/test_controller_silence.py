"""The emulated arms' one judgement of a silent controller (every drive family uses it)."""

from __future__ import annotations

from collections import Counter

import pytest

from firmware_sim.controller_silence import LATE_PERIODS, ControllerSilence


def test_nothing_is_judged_before_the_controllers_first_frame():
    for mode in ("realtime", "lockstep"):
        silence = ControllerSilence(mode, 0.001, 1.0, Counter())
        assert not silence.late(1e6)
        assert silence.idle(1e6) is None


def test_realtime_a_controller_silent_for_more_than_two_periods_is_late():
    silence = ControllerSilence("realtime", 0.001, 1.0, Counter())
    silence.heard(10.0)
    assert not silence.late(10.0 + LATE_PERIODS * 0.001 - 1e-6)
    assert silence.late(10.0 + LATE_PERIODS * 0.001 + 1e-6)
    assert silence.idle(100.0) is None           # the idle watchdog is lockstep's
    silence.heard(10.5)
    assert not silence.late(10.5015)


def test_lockstep_silence_counts_only_beyond_the_idle_watchdog_and_never_as_late():
    silence = ControllerSilence("lockstep", 0.001, 1.0, Counter())
    silence.heard(5.0)
    assert silence.idle(6.0) is None
    assert silence.idle(6.25) == pytest.approx(1.25)
    assert not silence.late(100.0)


def test_an_own_stall_is_excused_in_lockstep_and_counted():
    counters: Counter[str] = Counter()
    silence = ControllerSilence("lockstep", 0.001, 1.0, counters)
    silence.excuse(3.0)                           # before the first frame: nothing to excuse
    assert counters["stalls_excused"] == 0
    silence.heard(5.0)
    silence.excuse(3.0)
    assert silence.idle(8.9) is None              # 3.9 s of wall clock, 0.9 s of it the controller's
    assert silence.idle(9.5) == pytest.approx(1.5)
    assert counters["stalls_excused"] == 1


def test_realtime_follows_the_wall_clock_as_it_is():
    counters: Counter[str] = Counter()
    silence = ControllerSilence("realtime", 0.001, 1.0, counters)
    silence.heard(5.0)
    silence.excuse(3.0)
    assert silence.late(5.01) and counters["stalls_excused"] == 0
