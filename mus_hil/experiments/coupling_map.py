"""The coupling map: where, and by how much, the cooperative game (acd) beats the non-zero-sum one.

Every cell of β (the JTF share) × payload scale × trajectory frequency × r_cross/r runs acd, nzs
and nzs-et with the design options that let the games differ (the coupled design model ż = B̂(q)u3
and the cross-term basis, for both games alike), once per seed and once more at finer plant
integration. Per cell: the team cost J and the RMS error, acd vs each baseline in %, the noise
floor of that difference (seeds and integration), and the LQ limit's prediction of J_Nash / J_team.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product

import numpy as np

from mus_hil.experiments.cases import RunSpec, prepare_rig
from mus_hil.experiments.lq_game import cost_ratio, coupling

CONTROLLERS = ("acd", "nzs", "nzs-et")
BASELINES = ("nzs", "nzs-et")
# The integration part of the noise floor: the first seed again at this many plant steps per cycle
# (the simulator's default is one). The plant's scheme is second order, so 4 steps leave 1/16 of the
# default's integration error; 20 cost twice the run time and measured no better (docs/results.md).
CHECK_SUBSTEPS = 4
DESIGN = {"design_model": "coupled", "basis": "quadratic"}


@dataclass(frozen=True)
class Grid:
    betas: tuple[float, ...]
    payloads: tuple[float, ...]
    frequencies: tuple[float, ...]       # Hz, every joint
    cross_ratios: tuple[float, ...]      # r_cross / r of the non-zero-sum costs
    seeds: tuple[int, ...]
    duration: float                      # s of tracking per run

    def cells(self) -> list[tuple[float, float, float, float]]:
        return list(product(self.betas, self.payloads, self.frequencies, self.cross_ratios))

    def runs(self) -> int:
        return len(self.cells()) * (len(self.seeds) + 1) * len(CONTROLLERS)


FULL = Grid(betas=(0.0, 0.25, 0.5, 0.75, 1.0), payloads=(0.5, 1.0, 2.0, 3.0, 5.0),
            frequencies=(0.2, 0.5, 1.0, 1.5), cross_ratios=(0.0, 1.0, 10.0), seeds=(1, 2, 3, 4, 5), duration=10.0)
QUICK = Grid(betas=(0.0, 1.0), payloads=(1.0, 3.0), frequencies=(0.5, 1.5), cross_ratios=(1.0,), seeds=(1, 2),
             duration=10.0)


def cell_name(beta: float, payload: float, frequency: float, cross: float) -> str:
    return f"beta={beta:g},payload={payload:g},freq={frequency:g},cross={cross:g}"


def cell_settings(controller_settings: dict, r: np.ndarray, beta: float, cross: float) -> dict:
    """[controller.acd] / [controller.nzs] for one cell: the user's settings, the map's design options,
    β and R_ij = (r_cross/r) · r_j (nzs-et plays nzs's game)."""
    values = {**DESIGN, "jtf_weight": beta, "r_cross": [cross * float(v) for v in r]}
    return {c: {**controller_settings.get(c, {}), **values} for c in ("acd", "nzs")}


def map_specs(grid: Grid, *, mode: str, rig_path, dbc_path, controller_settings: dict) -> list[RunSpec]:
    r = base_r(rig_path, controller_settings)
    specs = []
    for beta, payload, frequency, cross in grid.cells():
        settings = cell_settings(controller_settings, r, beta, cross)
        runs = [(seed, None) for seed in grid.seeds] + [(grid.seeds[0], CHECK_SUBSTEPS)]
        for (seed, substeps), controller in product(runs, CONTROLLERS):
            specs.append(RunSpec(controller=controller, mode=mode, duration=grid.duration, seed=seed,
                                 rig_path=rig_path, dbc_path=dbc_path, controller_settings=settings,
                                 payload_scale=payload, frequency=frequency, substeps=substeps,
                                 case=cell_name(beta, payload, frequency, cross), trace_every=10 ** 9))
    return specs


def base_r(rig_path, controller_settings: dict) -> np.ndarray:
    from mus_hil.control.critic_settings import read_critic_settings
    rig = prepare_rig(RunSpec("nzs", rig_path=rig_path, controller_settings=controller_settings))
    return read_critic_settings(rig, "nzs").r


def rms(values: list[float]) -> float:
    """One RMS error for the whole arm: √(mean over joints of the joints' RMS²)."""
    return math.sqrt(sum(v * v for v in values) / len(values))


def _percent(a: float, b: float) -> float | None:
    return float(100.0 * (a - b) / b) if b and math.isfinite(a) and math.isfinite(b) else None


def _difference(runs: dict, seeds, baseline: str, key) -> dict:
    """acd vs baseline in % for one metric: mean over seeds, noise floor, and whether it is beyond it."""
    per_seed = []
    for seed in seeds:
        a, b = runs.get(("acd", seed, None)), runs.get((baseline, seed, None))
        if a is None or b is None or not (a["completed"] and b["completed"]):
            return {"percent": None, "per_seed": None, "noise_floor": None, "beyond_floor": None}
        per_seed.append(_percent(key(a), key(b)))
    if any(v is None for v in per_seed):
        return {"percent": None, "per_seed": per_seed, "noise_floor": None, "beyond_floor": None}
    mean = sum(per_seed) / len(per_seed)
    floor = max(abs(v - mean) for v in per_seed)
    a, b = runs.get(("acd", seeds[0], CHECK_SUBSTEPS)), runs.get((baseline, seeds[0], CHECK_SUBSTEPS))
    substep = None
    if a and b and a["completed"] and b["completed"]:
        fine = _percent(key(a), key(b))
        substep = None if fine is None else abs(fine - per_seed[0])
    floor += substep or 0.0
    return {"percent": float(mean), "per_seed": [float(v) for v in per_seed],
            "seed_spread": float(max(per_seed) - min(per_seed)),
            "substep_change": None if substep is None else float(substep), "noise_floor": float(floor),
            "beyond_floor": bool(abs(mean) > floor)}


def lq_predictions(rig_path, controller_settings: dict, grid: Grid) -> dict[tuple, dict]:
    """Per (β, payload, r_cross/r): κ and J_Nash / J_team (min, max) of the LQ limit, on the critics'
    design model (nominal payload: the payload is unknown to it) and on the arm with the payload."""
    from mus_hil.control.critic_settings import read_critic_settings
    from mus_hil.control.design_model import CoupledDesignModel
    from mus_hil.physics.links import load_links
    from mus_hil.physics.modules import rotor_mass_matrix
    from mus_hil.physics.payload import scale_last_link

    rig = prepare_rig(RunSpec("nzs", rig_path=rig_path, controller_settings=controller_settings))
    s = read_critic_settings(rig, "nzs")
    q0 = np.array(rig.trajectory.offset)
    rotors = rotor_mass_matrix([m.truth for m in rig.modules])
    gamma = np.diag([m.truth.gear_ratio for m in rig.modules])
    out = {}
    for payload in grid.payloads:
        links = load_links(rig.links_urdf, rig.gravity)
        if payload != 1.0:
            scale_last_link(links, payload)
        link_mass = links.mass_matrix(q0)
        for beta in grid.betas:
            design = CoupledDesignModel(rig, beta)
            b_design, m_design = design.input_matrix(q0), design.mass(q0)
            m_arm = rotors + (1.0 - beta) * link_mass
            b_arm = np.linalg.solve(m_arm, gamma)
            for cross in grid.cross_ratios:
                r_cross = cross * s.r
                out[(beta, payload, cross)] = {
                    "kappa_design": coupling(m_design), "kappa_arm": coupling(m_arm),
                    "ratio_design": cost_ratio(b_design, s.q, s.r, r_cross),
                    "ratio_arm": cost_ratio(b_arm, s.q, s.r, r_cross)}
    return out


def summarise(specs: list[RunSpec], results: list[dict], grid: Grid, *, mode: str, rig: str,
              controller_settings: dict, lq: dict[tuple, dict]) -> dict:
    by_cell: dict[str, dict] = {}
    for spec, r in zip(specs, results):
        by_cell.setdefault(spec.case, {})[(spec.controller, spec.seed, spec.substeps)] = r
    cells = []
    for beta, payload, frequency, cross in grid.cells():
        runs = by_cell.get(cell_name(beta, payload, frequency, cross), {})
        entry: dict = {"beta": beta, "payload": payload, "frequency_hz": frequency, "cross_ratio": cross,
                       "lq": lq[(beta, payload, cross)], "controllers": {}}
        for c in CONTROLLERS:
            mine = [runs[(c, seed, None)] for seed in grid.seeds if (c, seed, None) in runs]
            done = [r for r in mine if r["completed"]]
            entry["controllers"][c] = {
                "team_cost_j": _mean([r["integral_cost"] for r in done]) if len(done) == len(mine) else None,
                "rms_error_rad": _mean([rms(r["rms_error_rad"]) for r in done]) if len(done) == len(mine) else None,
                "stopped": [r["reason"] for r in mine if not r["completed"]],
            }
        for baseline in BASELINES:
            key = f"acd_vs_{baseline.replace('-', '_')}"
            entry[key] = {"team_cost_j": _difference(runs, grid.seeds, baseline, lambda r: r["integral_cost"]),
                          "rms_error": _difference(runs, grid.seeds, baseline, lambda r: rms(r["rms_error_rad"]))}
        cells.append(entry)
    return {"experiment": "map", "rig": rig, "mode": mode, "duration_s": grid.duration,
            "grid": {"beta": grid.betas, "payload_scale": grid.payloads, "frequency_hz": grid.frequencies,
                     "cross_ratio": grid.cross_ratios, "seeds": grid.seeds, "check_substeps": CHECK_SUBSTEPS},
            "design": DESIGN, "controller_settings": controller_settings, "cells": cells,
            "beyond_floor": beyond_floor(cells)}


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def beyond_floor(cells: list[dict]) -> dict:
    """Cells where acd's team cost / RMS error differs from nzs's by more than the noise floor."""
    out = {}
    for metric in ("team_cost_j", "rms_error"):
        found = [c for c in cells if c["acd_vs_nzs"][metric]["beyond_floor"]]
        better = [c for c in found if c["acd_vs_nzs"][metric]["percent"] < 0]
        out[metric] = {"cells": len(found), "acd_better": len(better),
                       "best_percent": min((c["acd_vs_nzs"][metric]["percent"] for c in better), default=None)}
    return out


def _pct(d: dict) -> str:
    if d["percent"] is None:
        return f"{'n/a':>16}"
    mark = "*" if d["beyond_floor"] else " "
    return f"{d['percent']:+7.2f}±{d['noise_floor']:<6.2f}{mark}"


def _ratio(ratio) -> str:
    return "no Nash" if ratio is None else f"{ratio[0]:.4f}-{ratio[1]:.4f}"


def format_table(data: dict) -> str:
    lines = [f"Coupling map: {data['rig']}, {data['duration_s']:g} s tracking, seeds "
             f"{','.join(str(s) for s in data['grid']['seeds'])}, mode {data['mode']}, "
             "design model coupled + cross-term basis (acd and nzs alike)",
             "acd vs nzs / nzs-et in % (mean over seeds ± noise floor: seed spread + integration; "
             "* beyond the floor); LQ: J_Nash/J_team on the design model (nominal payload) and on the arm",
             f"{'beta':>4} {'payl':>4} {'f Hz':>4} {'x':>4} {'J acd':>8} {'J nzs':>8} "
             f"{'dJ vs nzs %':>16} {'dRMS vs nzs %':>16} {'dJ vs nzs-et %':>16} "
             f"{'kappa':>6} {'LQ design':>13} {'LQ arm':>13}"]
    for c in data["cells"]:
        j = c["controllers"]
        stopped = [f"{name} stopped" for name in CONTROLLERS if j[name]["stopped"]]
        ja, jn = j["acd"]["team_cost_j"], j["nzs"]["team_cost_j"]
        line = (f"{c['beta']:>4g} {c['payload']:>4g} {c['frequency_hz']:>4g} {c['cross_ratio']:>4g} "
                f"{'-' if ja is None else f'{ja:.5f}':>8} {'-' if jn is None else f'{jn:.5f}':>8} "
                f"{_pct(c['acd_vs_nzs']['team_cost_j'])} {_pct(c['acd_vs_nzs']['rms_error'])} "
                f"{_pct(c['acd_vs_nzs_et']['team_cost_j'])} {c['lq']['kappa_arm']:>6.3f} "
                f"{_ratio(c['lq']['ratio_design']):>13} {_ratio(c['lq']['ratio_arm']):>13}")
        if stopped:
            line += "  " + ", ".join(stopped)
        lines.append(line)
    b = data["beyond_floor"]
    for metric, label in (("team_cost_j", "team cost J"), ("rms_error", "RMS error")):
        m = b[metric]
        best = "" if m["best_percent"] is None else f", best {m['best_percent']:+.2f} %"
        lines.append(f"{label}: acd and nzs differ beyond the noise floor in {m['cells']} of {len(data['cells'])} "
                     f"cells, acd better in {m['acd_better']}{best}")
    return "\n".join(lines)
