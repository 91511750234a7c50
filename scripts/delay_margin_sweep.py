"""A control law's delay margin against one of its settings: for each value, the largest command
delay (a fraction of the period, as a realtime loop's SYNC -> command latency makes it) at which a
lockstep run still completes, found by bisection.

    python scripts/delay_margin_sweep.py LAW KEY VALUES [DURATION_S] [RESOLUTION]
    python scripts/delay_margin_sweep.py acd jtf_weight 0,0.25,0.5,0.75,1 20 0.02
    python scripts/delay_margin_sweep.py acd filter_lambda 100:100,200:200,400:400

KEY is a key of the rig's [controller.LAW] table; a value with ':' is a per-joint list. Assumes that
a run which completes at a delay also completes at every shorter one (bisection); each line gives
the last delay that completed and the first that stopped, with that stop's reason. Deterministic
(direct mode, the rig's seed); tracking RMS of the completed run at the margin is printed beside it.
"""

from __future__ import annotations

import sys

from firmware_sim.simulator import SIMULATOR
from mus_hil.errors import MusHilError
from mus_hil.experiments.cases import RunSpec, prepare_rig
from mus_hil.protocol import Protocol
from mus_hil.rig import RigConfig
from mus_hil.runs import RunOptions, run_simulated
from mus_hil.simulation import SimOverrides


def parse_value(text: str):
    return [float(v) for v in text.split(":")] if ":" in text else float(text)


def with_setting(law: str, key: str, value) -> RigConfig:
    """The default rig with one `[controller.LAW]` key set, as the experiments prepare it."""
    return prepare_rig(RunSpec(law, controller_settings={law: {key: value}}))


def run(rig: RigConfig, protocol: Protocol, law: str, fraction: float, duration: float):
    overrides = SimOverrides(command_delay_s=fraction * rig.cycle_period) if fraction > 0 else SimOverrides()
    return run_simulated(rig, protocol, RunOptions(controller=law, mode="direct", duration=duration, digest=False),
                         simulator=SIMULATOR, overrides=overrides)


def margin(rig: RigConfig, protocol: Protocol, law: str, duration: float, resolution: float):
    """(last completed fraction, its result, first stopped fraction, its reason); None where none."""
    ok, bad = 0.0, 0.99
    ok_result = run(rig, protocol, law, ok, duration)
    if not ok_result.completed:
        return None, None, 0.0, ok_result.reason
    bad_result = run(rig, protocol, law, bad, duration)
    if bad_result.completed:
        return bad, bad_result, None, None
    reason = bad_result.reason
    while bad - ok > resolution:
        middle = round((ok + bad) / 2, 4)
        result = run(rig, protocol, law, middle, duration)
        if result.completed:
            ok, ok_result = middle, result
        else:
            bad, reason = middle, result.reason
    return ok, ok_result, bad, reason


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        return 2
    try:
        law, key, values = argv[0], argv[1], [parse_value(v) for v in argv[2].split(",")]
        duration = float(argv[3]) if len(argv) > 3 else 20.0
        resolution = float(argv[4]) if len(argv) > 4 else 0.02
    except ValueError as exc:
        print(f"delay_margin_sweep: bad number: {exc}", file=sys.stderr)
        return 2
    if not (duration > 0 and 0 < resolution < 1):
        print("delay_margin_sweep: DURATION_S must be > 0 and RESOLUTION in (0, 1)", file=sys.stderr)
        return 2
    protocol = None
    for value in values:
        try:
            rig = with_setting(law, key, value)
            protocol = protocol or Protocol.load(None, rig.node_ids)
            ok, result, bad, reason = margin(rig, protocol, law, duration, resolution)
        except MusHilError as exc:
            print(f"delay_margin_sweep: {exc}", file=sys.stderr)
            return 2
        rms = "" if result is None else \
            "(tracking RMS " + ", ".join(f"{r * 1e3:.2f}" for r in result.metrics.rms_error()) + " mrad)"
        completed = "none" if ok is None else f"{ok:.3f} T"
        stopped = "none up to 0.99 T" if bad is None else f"{bad:.3f} T ({reason})"
        print(f"{law} {key}={value}: completes at {completed} {rms}; stops at {stopped}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
