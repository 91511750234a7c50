"""How much command delay each control law tolerates: lockstep runs in which every command acts a
fraction of a period after its SYNC (as a realtime loop's SYNC -> command latency makes it).

    python scripts/command_delay_margin.py [LAWS] [FRACTIONS] [DURATION_S]
    python scripts/command_delay_margin.py acd,nzs,pd 0.25,0.4,0.45,0.48,0.5,0.7,0.85,0.95 20

Prints one line per law and delay: completed, or the safe stop's reason. Deterministic (direct mode).
"""

from __future__ import annotations

import sys

from delay_margin_sweep import run      # this script's folder: the same delayed run
from mus_hil.protocol import Protocol
from mus_hil.rig import load_rig


def main(argv: list[str]) -> int:
    laws = (argv[0] if argv else "acd,nzs,pd").split(",")
    fractions = [float(x) for x in (argv[1] if len(argv) > 1 else "0.25,0.45,0.5,0.7").split(",")]
    duration = float(argv[2]) if len(argv) > 2 else 20.0
    rig = load_rig()
    protocol = Protocol.load(None, rig.node_ids)
    for law in laws:
        for fraction in fractions:
            delay = fraction * rig.cycle_period
            result = run(rig, protocol, law, fraction, duration)
            outcome = "completed" if result.completed else f"stopped: {result.reason}"
            saturated = result.counters.get("torque_saturated", 0)
            print(f"{law:6s} delay {fraction:.2f} T ({delay * 1e6:.0f} us): {outcome}; torque saturated in "
                  f"{saturated} cycles", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
