#!/usr/bin/env python3
"""Campaign throughput on a local Dask cluster: the same CPU-bound map runs with 1 worker and with 2,
side by side, and beside them the machine's own ceiling for two processes (pure-Python arithmetic in
1 and in 2 processes), with the load average before and after.

Usage: python scripts/campaign_throughput.py [RUNS]   (default 48 runs of the coupling map, 10 s each)
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time

from mus_hil.cli.simulator import load_simulator
from mus_hil.experiments import coupling_map
from mus_hil.experiments.campaign import Engine, run_campaign

SPIN_ITERATIONS = 20_000_000


def spin(n: int) -> float:
    started = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - started


def machine_ceiling() -> float:
    """Throughput of two processes of arithmetic over one: what two workers can give at best here."""
    one = spin(SPIN_ITERATIONS)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(spin, [1, 1])                  # both processes started and imported before the clock
        started = time.perf_counter()
        pool.map(spin, [SPIN_ITERATIONS, SPIN_ITERATIONS], chunksize=1)
        two = time.perf_counter() - started
    return 2 * one / two


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv: list[str]) -> int:
    runs = int(argv[1]) if len(argv) > 1 else 48
    specs = coupling_map.map_specs(coupling_map.FULL, mode="direct", rig_path=None, dbc_path=None,
                                   controller_settings={})[:runs]
    simulator = load_simulator()
    print(f"load average before: {load()}")
    ceiling = machine_ceiling()
    rates = {}
    for workers in (1, 2):
        run = run_campaign(specs, simulator, Engine(workers=workers))
        rates[workers] = 60 * len(specs) / run.wall_time_s
        print(f"{workers} worker(s): {len(specs)} runs in {run.wall_time_s:.1f} s, {rates[workers]:.1f} runs/min "
              f"(cluster start included); load average {load()}")
    print(f"2 workers / 1 worker: {rates[2] / rates[1]:.2f}x; the machine's ceiling for two processes: "
          f"{ceiling:.2f}x (arithmetic in 2 processes over 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
