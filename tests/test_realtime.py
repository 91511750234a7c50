"""Realtime mode without timing anything: deadline misses on a fake clock, the drift-free timer,
the SYNC counter, the timing statistics, process set-up, and the periodic-SYNC path."""

from __future__ import annotations

import gc
import math
import random
from dataclasses import replace

import pytest
from fake_nodes import FakeClock, fake_session, is_zero_idle, quick_rig

from firmware_sim.simulator import SIMULATOR
from mus_hil.cycle_clock import DriftFreeTimer, SyncCounter
from mus_hil.errors import EXIT_FAILED, EXIT_SAFE_STOP
from mus_hil.protocol import CommandMode, Nmt, NmtCommand
from mus_hil.realtime_setup import Platform, apply_process_setup, gc_paused
from mus_hil.rig import RealtimeConfig, load_rig
from mus_hil.run_summary import verdict
from mus_hil.runs import RunOptions, run_simulated
from mus_hil.timing import CycleTiming, LatencyHistogram, TimingStats


@pytest.fixture(scope="module")
def rig():
    return quick_rig(load_rig())


def with_safety(rig, **safety):
    return replace(rig, safety=replace(rig.safety, **safety))


def test_clean_realtime_run_has_no_misses(rig, protocol):
    session, nodes, clock = fake_session(rig, protocol)
    result = session.run()
    assert result.completed and result.exit_code == 0, result.reason
    slots = round((rig.trajectory.approach_s + 0.2) / rig.cycle_period) + 1
    assert result.timing["cycles"] == slots and result.timing["deadline_misses"] == 0
    # Drift-free: every loop SYNC went out exactly on the grid start + k*T of the fake clock.
    times = nodes.sync_times()[-slots:]
    assert all(abs((t - times[0]) - k * rig.cycle_period) < 1e-9 for k, t in enumerate(times))


def test_isolated_feedback_misses_hold_the_last_command(rig, protocol):
    session, nodes, _ = fake_session(rig, protocol, configure=lambda n: n.drop.update({40, 120}))
    result = session.run()
    assert result.completed and result.exit_code == 0, result.reason
    assert result.timing["feedback_misses"] == 2 and result.timing["max_misses_in_a_row"] == 1
    groups = nodes.commands_after_each_sync()
    for n in (40, 120):
        before, held = groups[n - 2], groups[n - 1]
        assert [c.torque for c in held] == [c.torque for c in before]        # same torques, resent
        assert all(c.mode == CommandMode.TORQUE for c in held)
        assert all(h.counter == (b.counter + 1) % 16 for h, b in zip(held, before))  # fresh alive counter
        assert [c.torque for c in groups[n]] != [c.torque for c in held]     # computed again after


def test_misses_in_a_row_stop_the_run_safely(rig, protocol):
    strict = with_safety(rig, deadline_miss_limit=5)
    session, nodes, _ = fake_session(strict, protocol, configure=lambda n: n.drop.update(range(50, 70)))
    result = session.run()
    assert not result.completed and result.exit_code == EXIT_SAFE_STOP
    assert "5 cycle deadlines missed in a row" in result.reason
    assert result.timing["feedback_misses"] == 5
    last = nodes.decoded_sent()[-3:]
    assert all(is_zero_idle(c) for c in last[:2]) and last[2] == Nmt(NmtCommand.STOP, 0)


def test_late_answers_from_an_earlier_cycle_are_discarded(rig, protocol):
    session, nodes, _ = fake_session(rig, protocol, configure=lambda n: n.late.add(30))
    result = session.run()
    assert result.completed, result.reason
    assert result.counters["stale_feedback"] == 2 and result.timing["feedback_misses"] == 1


def test_a_late_wake_up_skips_slots_instead_of_bursting(protocol):
    rig = quick_rig(load_rig(), miss_tolerance=0.1)
    period = rig.cycle_period
    session, nodes, _ = fake_session(rig, protocol, configure=lambda n: n.stall.update({60: 12.3 * period}))
    result = session.run()
    assert result.completed and result.exit_code == 0, result.reason
    assert result.timing["skipped_cycles"] == 12 and result.timing["max_misses_in_a_row"] == 12
    # No burst: the SYNC after the stall went out at once (0.3 periods late, under half a period),
    # every other one exactly on the grid start + k*T.
    times = nodes.sync_times()[-250:]
    off_grid = [t for t in times if abs((t - times[0]) / period - round((t - times[0]) / period)) > 1e-6]
    gaps = [(b - a) / period for a, b in zip(times, times[1:])]
    assert len(off_grid) == 1 and max(gaps) == pytest.approx(13.3) and min(gaps) == pytest.approx(0.7)


def test_a_long_stall_stops_the_run(rig, protocol):
    period = rig.cycle_period
    limit = rig.safety.deadline_miss_limit
    session, nodes, _ = fake_session(rig, protocol, configure=lambda n: n.stall.update({60: (limit + 5) * period}))
    result = session.run()
    assert result.exit_code == EXIT_SAFE_STOP and "missed in a row" in result.reason
    last = nodes.decoded_sent()[-3:]
    assert all(is_zero_idle(c) for c in last[:2]) and last[2] == Nmt(NmtCommand.STOP, 0)


def test_a_stall_over_the_end_of_the_run_counts_the_slots_it_took(protocol):
    """The loop is held up from a few cycles before the end until after it: those slots had no
    cycle, so they are deadline misses, not a clean finish."""
    rig = quick_rig(load_rig(), miss_tolerance=0.005)
    period = rig.cycle_period
    total = round((rig.trajectory.approach_s + 0.2) / period)
    session, nodes, _ = fake_session(rig, protocol, configure=lambda n: n.stall.update({total - 30: 100 * period}))
    result = session.run()
    cycles, skipped = result.timing["cycles"], result.timing["skipped_cycles"]
    assert cycles + skipped == total + 1 and skipped >= 25, (cycles, skipped)
    assert result.exit_code == EXIT_FAILED and "exceed the tolerance" in result.reason


def test_a_realtime_run_in_which_no_cycle_ran_is_a_safe_stop(rig, protocol):
    """The loop held up from its start past its end: not a clean finish, the safe stop's path."""
    session, nodes, _ = fake_session(rig, protocol)
    total = round((rig.trajectory.approach_s + 0.2) / rig.cycle_period)
    start_up = session._start_up

    def then_stalled():
        start_up()
        session.trigger.begin_cycle = lambda: CycleTiming(total + 1, math.nan, 0.0, math.nan, math.nan, math.nan,
                                                          total + 1)
    session._start_up = then_stalled
    result = session.run()
    assert not result.completed and result.exit_code == EXIT_SAFE_STOP
    assert result.reason == f"no cycle ran: all {total + 1} slots of the run passed while this process was held up"
    assert nodes.decoded_sent()[-1] == Nmt(NmtCommand.STOP, 0)


def test_misses_beyond_the_tolerance_fail_a_completed_run(protocol):
    rig = quick_rig(load_rig(), miss_tolerance=0.005)
    session, _, _ = fake_session(rig, protocol, configure=lambda n: n.drop.update({20, 60, 100}))
    result = session.run()
    assert result.completed and result.exit_code == EXIT_FAILED
    assert "exceed the tolerance" in result.reason
    assert verdict(result).startswith("TIMING: deadline misses in 1.00% of cycles exceed the tolerance 0.50%")


def test_lockstep_holds_a_cycle_whose_feedback_is_lost(rig, protocol):
    """Lockstep degrades like realtime: one lost answer is one held, counted cycle."""
    session, _, _ = fake_session(rig, protocol, mode="lockstep", configure=lambda n: n.drop.add(10))
    result = session.run()
    assert result.completed, result.reason
    assert result.counters["feedback_misses"] == 1 and result.timing["feedback_misses"] == 1


# ---- the pieces -------------------------------------------------------------------------------
def test_drift_free_timer_keeps_absolute_deadlines_under_jittery_sleep():
    clock = FakeClock(0.0)
    rng = random.Random(3)

    def jittery_sleep(seconds):
        clock.now += seconds + rng.uniform(0.0, 3e-4)       # always late, never early
    timer = DriftFreeTimer(1e-3, clock, jittery_sleep)
    timer.start()
    slots = [timer.next_slot() for _ in range(2000)]
    assert [s.index for s in slots] == list(range(2000)) and not any(s.skipped for s in slots)
    assert all(s.due == pytest.approx(s.index * 1e-3, abs=1e-12) for s in slots)
    assert clock.now < 2.0 + 1e-3          # lateness never accumulated


def test_drift_free_timer_skips_to_the_next_slot_ahead():
    clock = FakeClock(0.0)
    timer = DriftFreeTimer(1e-3, clock, clock.sleep)
    timer.start()
    timer.next_slot()
    clock.now += 4.6e-3                     # the caller was busy for 4.6 periods
    slot = timer.next_slot()
    assert (slot.index, slot.skipped) == (5, 4) and slot.due == pytest.approx(5e-3)
    clock.now += 0.3e-3                     # a little late: less than half a period, sent at once
    slot = timer.next_slot()
    assert (slot.index, slot.skipped) == (6, 0)


def test_sync_counter_wraps_counts_gaps_and_ignores_repeats():
    counter = SyncCounter()
    assert counter.advance(239) == (0, 0)
    assert counter.advance(240) == (1, 0)
    assert counter.advance(1) == (2, 0)     # 240 -> 1 is the wrap, not a gap
    assert counter.advance(4) == (5, 2)     # 2 and 3 never seen
    assert counter.advance(4) is None       # the same SYNC twice
    assert counter.advance(5) == (6, 0)


def test_latency_histogram_percentiles_and_overflow():
    h = LatencyHistogram(resolution=1e-6, limit=1e-3)
    for us in range(1, 101):
        h.add(us * 1e-6)
    h.add(float("nan"))                     # a stamp that did not apply: ignored
    assert h.count == 100
    # The upper edge of the bin: at most one resolution above the true value.
    assert h.percentile(50) == pytest.approx(50e-6, abs=1.01e-6)
    assert h.percentile(99) == pytest.approx(99e-6, abs=1.01e-6)
    h.add(0.25)                             # beyond the range: overflow bin, exact max
    assert h.percentile(100) == 0.25 and h.summary_us()["max"] == 250000.0


def test_latency_histogram_percentiles_are_the_nearest_rank_bins_upper_edge():
    """Every percentile is the upper edge of the bin of the nearest-rank sample (the exact max when that
    sample is the largest or beyond the range), whatever the mix."""
    rng = random.Random(7)
    for _ in range(50):
        h = LatencyHistogram(resolution=1e-6, limit=1e-3)
        values = [rng.choice((rng.uniform(0.0, 2e-3), rng.expovariate(1e4), 0.0)) for _ in range(rng.randint(1, 400))]
        for v in values:
            h.add(v)
        ordered = sorted(values)
        for p in (0.0, 10.0, 50.0, 90.0, 99.0, 99.9, 100.0):
            v = ordered[max(1, math.ceil(p / 100.0 * len(values))) - 1]
            expected = ordered[-1] if v >= 1e-3 else min((int(v / 1e-6) + 1) * 1e-6, ordered[-1])
            assert h.percentile(p) == expected
        assert list(h.summary_us().values())[2:6] == [
            round(h.percentile(p) * 1e6, 1) for p in (50, 90, 99, 99.9)]


def test_timing_stats_runs_of_misses():
    stats = TimingStats(1e-3, miss_limit=10)

    def cycle(miss="", skipped=0):
        return stats.record(CycleTiming(0, 0.0, 0.0, math.nan if miss == "feedback" else 1e-4,
                                        2e-4, 3e-4, skipped, miss))
    assert cycle() == 0
    assert cycle("feedback") == 1 and cycle("overrun") == 2
    assert cycle(skipped=3) == 5            # the stall's skipped slots end the run of misses ...
    assert cycle() == 0                     # ... and an on-time cycle resets it
    assert stats.deadline_misses == 5 and stats.worst_in_a_row == 5
    summary = stats.as_dict()
    assert summary["cycles"] == 5 and summary["latency_us"]["sync_to_command"]["count"] == 5


# ---- process set-up ---------------------------------------------------------------------------
def fake_platform(permitted: bool) -> tuple[Platform, list]:
    calls = []

    def fifo(priority):
        if not permitted:
            raise PermissionError(1, "Operation not permitted")
        calls.append(("fifo", priority))
    return Platform(set_fifo=fifo, set_affinity=lambda cpus: calls.append(("cpus", cpus)),
                    allowed_cpus=lambda: {0, 1}, mlockall=lambda: calls.append("mlockall") or 0,
                    memlock_limit=lambda: None if permitted else 8 << 20, rtprio_limit=lambda: 0,
                    has_ipc_lock=lambda: False, python="/usr/bin/python3"), calls


def test_process_setup_applies_what_is_permitted():
    platform, calls = fake_platform(True)
    report = apply_process_setup(RealtimeConfig(priority=70, cpus=(1,)), platform)
    assert calls == [("fifo", 70), ("cpus", {1}), "mlockall"]
    assert not report.missing and len(report.lines()) == 1 and "SCHED_FIFO priority 70" in report.lines()[0]


def test_process_setup_names_what_is_missing_in_one_warning():
    platform, calls = fake_platform(False)
    report = apply_process_setup(RealtimeConfig(priority=80), platform)
    assert calls == []                      # mlockall not even tried with a finite limit
    lines = report.lines()
    assert len(lines) == 2 and lines[1].startswith("warning: realtime set-up incomplete")
    assert "LimitRTPRIO=80" in lines[1] and "cap_sys_nice" in lines[1] and "LimitMEMLOCK=infinity" in lines[1]


def test_gc_is_disabled_only_inside_the_loop():
    assert gc.isenabled()
    with gc_paused("disable"):
        assert not gc.isenabled()
    assert gc.isenabled()
    with gc_paused("off"):
        assert gc.isenabled()


# ---- periodic SYNC (python-can send_periodic; the kernel's BCM on SocketCAN) --------------------
@pytest.fixture(scope="module")
def periodic_rig():
    return quick_rig(load_rig(), sync="periodic", miss_tolerance=0.1)


def test_periodic_sync_paces_the_cycles_by_its_counter(periodic_rig, protocol):
    session, nodes, _ = fake_session(periodic_rig, protocol)
    result = session.run()
    assert result.completed and result.exit_code == 0, result.reason
    assert result.timing["sync_source"] == "periodic" and result.timing["deadline_misses"] == 0
    slots = round((periodic_rig.trajectory.approach_s + 0.2) / periodic_rig.cycle_period) + 1
    assert result.timing["cycles"] == slots
    assert not any(f.arbitration_id == 0x080 for _, f in nodes.sent)      # the task sends SYNC, not us
    groups = nodes.commands_after_each_sync()
    assert all(len(g) == 2 for g in groups[:slots])                        # one command per node per SYNC
    # The task is stopped before the safe stop: the zero commands and NMT stop are the last frames.
    last_sent = nodes.sent[-1][0]
    assert nodes._periodic is None and nodes.periodic_times[-1] <= last_sent
    last = nodes.decoded_sent()[-3:]
    assert all(is_zero_idle(c) for c in last[:2]) and last[2] == Nmt(NmtCommand.STOP, 0)


def test_periodic_sync_backlog_after_a_stall_is_skipped_not_bursted(periodic_rig, protocol):
    period = periodic_rig.cycle_period
    session, nodes, _ = fake_session(periodic_rig, protocol, configure=lambda n: n.stall.update({60: 10.5 * period}))
    result = session.run()
    assert result.completed, result.reason
    # The stalled cycle misses its deadline; of the 10 SYNCs that queued up behind it the newest
    # (half a period old) is run, the 9 before it are skipped: 10 deadline misses in a row.
    assert result.timing["skipped_cycles"] == 9 and result.timing["max_misses_in_a_row"] == 10
    groups = nodes.commands_after_each_sync()
    # no burst: one cycle per SYNC at most; the one run after the stall also carries the stalled
    # cycle's held command, sent when it woke up
    sizes = [len(g) for g in groups]
    assert sizes.count(0) == 10 and sizes.count(4) == 1 and set(sizes) == {0, 2, 4}


class SlowLaw:
    """A control law that takes `periods` cycle periods of the fake clock per step."""

    def __init__(self, law, clock, period: float, periods: float) -> None:
        self.law, self.clock, self.cost = law, clock, period * periods

    def step(self, t, measurement, reference):
        self.clock.now += self.cost
        return self.law.step(t, measurement, reference)


def test_a_loop_slower_than_the_periodic_sync_runs_the_newest_sync_and_counts_the_rest(periodic_rig, protocol):
    """A control step of 2.5 periods and a reader slower than the traffic (as Python under
    emulation): each cycle drains the SYNCs queued meanwhile and runs the newest, the older ones
    are skipped and counted, and the run stops on its deadline misses -- not on 'no SYNC', though
    SYNCs kept coming."""
    period = periodic_rig.cycle_period
    rig = replace(periodic_rig, safety=replace(periodic_rig.safety, deadline_miss_limit=30))
    session, nodes, clock = fake_session(rig, protocol)
    session.law = SlowLaw(session.law, clock, period, 2.5)
    read = nodes.recv

    def slow_read(timeout):          # reading a frame costs 0.4 periods: slower than the traffic
        clock.now += 0.4 * period
        return read(timeout)

    nodes.recv = slow_read
    result = session.run()
    assert not result.completed and result.exit_code == EXIT_SAFE_STOP
    assert "cycle deadlines missed in a row (limit 30; last: overrun)" in result.reason, result.reason
    assert "no SYNC" not in result.reason
    # (the start-up checks' cycles skip SYNCs too; only the loop's count as deadline misses)
    assert result.counters["sync_skipped"] >= result.timing["skipped_cycles"] >= 10
    # the cycles run on the newest SYNC, several periods apart, each with both nodes' commands
    groups = nodes.commands_after_each_sync()
    answered = [i for i, g in enumerate(groups) if g]
    assert len(answered) >= 6 and all(b - a >= 3 for a, b in zip(answered[1:], answered[2:]))
    assert all(len(groups[i]) == 2 for i in answered[:-1])     # the last: its commands + the safe stop


def test_periodic_sync_feedback_miss_holds_the_command(periodic_rig, protocol):
    session, nodes, _ = fake_session(periodic_rig, protocol, configure=lambda n: n.drop.add(25))
    result = session.run()
    assert result.completed and result.timing["feedback_misses"] == 1
    groups = nodes.commands_after_each_sync()
    assert [c.torque for c in groups[24]] == [c.torque for c in groups[23]]


def test_periodic_sync_drives_the_cycle_over_a_virtual_bus(protocol):
    """On a virtual bus send_periodic is python-can's thread (the fake-clock tests above cover the
    cycle logic that runs on the rig's BCM); here the real frames go round. Nothing is timed: on a
    loaded machine that thread may fall far behind and the held torques (joint-torque feedback
    with a delay of many cycles) may end the run by a safe stop -- but SYNC must keep coming,
    counted by its counter, and the task must be gone afterwards (the leak check sees threads)."""
    base = quick_rig(load_rig(), sync="periodic", miss_tolerance=1.0)
    rig = replace(base, safety=replace(base.safety, deadline_miss_limit=100_000),
                  controller={**base.controller, "pd": {"kp": [6.0, 4.0], "kd": [0.08, 0.05]}})
    result = run_simulated(rig, protocol, RunOptions(mode="realtime", duration=0.2, bus="virtual:periodic"),
                           simulator=SIMULATOR)
    assert result.timing["sync_source"] == "periodic"
    assert "no SYNC on the bus" not in result.reason
    assert result.completed or result.exit_code == EXIT_SAFE_STOP, result.reason
    slots = round((rig.trajectory.approach_s + 0.2) / rig.cycle_period) + 1
    # Slots run or given up never exceed the SYNCs counted (a backlog at the very end is not counted).
    assert result.timing["cycles"] + result.timing["skipped_cycles"] <= slots
    assert result.timing["cycles"] > 0 or not result.completed
