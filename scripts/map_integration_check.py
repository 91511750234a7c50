#!/usr/bin/env python3
"""How the coupling map's integration check behaves: one cell's acd vs nzs difference (team cost J and
RMS error, seed 1) at 1, 2, 4 and 20 plant steps per cycle.

Usage: python scripts/map_integration_check.py BETA PAYLOAD FREQUENCY_HZ [R_CROSS_RATIO]
"""

from __future__ import annotations

import dataclasses
import sys

from mus_hil.cli.simulator import load_simulator
from mus_hil.experiments import coupling_map
from mus_hil.experiments.cases import run_case

STEPS = (None, 2, 4, 20)


def main(argv: list[str]) -> int:
    if len(argv) not in (4, 5):
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    beta, payload, frequency = (float(x) for x in argv[1:4])
    cross = float(argv[4]) if len(argv) == 5 else 1.0
    grid = dataclasses.replace(coupling_map.QUICK, betas=(beta,), payloads=(payload,), frequencies=(frequency,),
                               cross_ratios=(cross,), seeds=(1,))
    specs = [s for s in coupling_map.map_specs(grid, mode="direct", rig_path=None, dbc_path=None,
                                               controller_settings={})
             if s.controller in ("acd", "nzs") and s.substeps is None]
    simulator = load_simulator()
    print(f"cell {coupling_map.cell_name(beta, payload, frequency, cross)}, seed 1, {grid.duration:g} s")
    print(f"{'steps/cycle':>11} {'J acd':>10} {'J nzs':>10} {'dJ %':>8} {'dRMS %':>8}")
    for steps in STEPS:
        out = {s.controller: run_case(dataclasses.replace(s, substeps=steps), simulator) for s in specs}
        a, b = out["acd"], out["nzs"]
        if not (a["completed"] and b["completed"]):
            print(f"{steps or 1:>11} stopped: {a['reason'] if not a['completed'] else b['reason']}")
            continue
        ja, jb = a["integral_cost"], b["integral_cost"]
        ea, eb = coupling_map.rms(a["rms_error_rad"]), coupling_map.rms(b["rms_error_rad"])
        print(f"{steps or 1:>11} {ja:>10.6f} {jb:>10.6f} {100 * (ja - jb) / jb:>+8.2f} {100 * (ea - eb) / eb:>+8.2f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
