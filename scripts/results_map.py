"""The coupling-map section of docs/results.md, from the JSON of `mus-hil experiment map`."""

from __future__ import annotations

HEADING = "## The coupling map: where cooperation pays"


def _cell(d: dict) -> str:
    if d["percent"] is None:
        return "n/a"
    text = f"{d['percent']:+.2f} ± {d['noise_floor']:.2f}"
    return f"**{text}**" if d["beyond_floor"] else text


def _ratio(r) -> str:
    return "no Nash" if r is None else f"{r[0]:.4f}–{r[1]:.4f}"


def _span(values: list[float]) -> str:
    return "n/a" if not values else f"{min(values):+.1f} … {max(values):+.1f} %"


def map_section(data: dict, command: str) -> list[str]:
    grid, cells = data["grid"], data["cells"]
    index = {(c["beta"], c["payload"], c["frequency_hz"], c["cross_ratio"]): c for c in cells}
    camp = data.get("campaign") or {}
    L: list[str] = []
    w = L.append
    w(HEADING)
    w("")
    w(f"```\n{command}\n```")
    w("")
    w(f"Rig `{data['rig']}`, {data['duration_s']:g} s of tracking per run, mode `{data['mode']}`, sensor seeds "
      f"{', '.join(str(s) for s in grid['seeds'])}; every cell runs acd, nzs and nzs-et with the coupled design "
      "model and the cross-term basis (`design_model = \"coupled\"`, `basis = \"quadratic\"`, both games alike), "
      "β = `jtf_weight`, r_cross = (r_cross/r)·r for the NZS players; the payload scales the simulated arm's last "
      "link (mass and inertia), not the critics' design model. Each entry: acd vs nzs in % (mean over seeds) ± the "
      "noise floor (the largest departure of one seed from that mean, plus the change of the first seed's "
      f"difference at {grid['check_substeps']} plant substeps per cycle); **bold**: beyond the floor.")
    if camp:
        w("")
        w(f"Campaign: {camp['runs']} runs ({camp['computed']} computed in this invocation, {camp['cached']} from "
          f"the cache) in {camp['wall_time_s'] / 60:.1f} min on {camp['engine']}, load average "
          f"{camp['load_average']} at the end (the shared reference machine, 2 vCPU x86_64, 24 GiB).")
    w("")
    payloads = grid["payload_scale"]
    for cross in grid["cross_ratio"]:
        w(f"**r_cross/r = {cross:g}: team cost J / RMS error, acd vs nzs [%]**")
        w("")
        w("| β | f [Hz] | " + " | ".join(f"payload ×{p:g}" for p in payloads) + " |")
        w("|---|---|" + "---|" * len(payloads))
        for beta in grid["beta"]:
            for freq in grid["frequency_hz"]:
                row = []
                for p in payloads:
                    c = index[(beta, p, freq, cross)]
                    stopped = [n for n, v in c["controllers"].items() if v["stopped"] and n != "nzs-et"]
                    if stopped:
                        row.append(", ".join(f"{n} stopped" for n in stopped))
                    else:
                        row.append(f"{_cell(c['acd_vs_nzs']['team_cost_j'])} / {_cell(c['acd_vs_nzs']['rms_error'])}")
                w(f"| {beta:g} | {freq:g} | " + " | ".join(row) + " |")
        w("")
    w("**LQ limit, J_Nash / J_team over initial errors** (on the arm with the payload, β's share of the link "
      "inertia left in the error model; in brackets the coupling κ = |M₁₂|/√(M₁₁M₂₂) there) and on the critics' "
      "design model, which keeps the rig's nominal links whatever the payload")
    w("")
    w("| r_cross/r | β | design model | " + " | ".join(f"arm, payload ×{p:g}" for p in payloads) + " |")
    w("|---|---|---|" + "---|" * len(payloads))
    freq0 = grid["frequency_hz"][0]
    for cross in grid["cross_ratio"]:
        for beta in grid["beta"]:
            row = [f"{_ratio(index[(beta, p, freq0, cross)]['lq']['ratio_arm'])} "
                   f"(κ {index[(beta, p, freq0, cross)]['lq']['kappa_arm']:.2f})" for p in payloads]
            lq = index[(beta, payloads[0], freq0, cross)]["lq"]
            design = f"{_ratio(lq['ratio_design'])} (κ {lq['kappa_design']:.2f})"
            w(f"| {cross:g} | {beta:g} | {design} | " + " | ".join(row) + " |")
    w("")
    et = [c["acd_vs_nzs_et"]["team_cost_j"]["percent"] for c in cells
          if c["acd_vs_nzs_et"]["team_cost_j"]["percent"] is not None]
    et_err = [c["acd_vs_nzs_et"]["rms_error"]["percent"] for c in cells
              if c["acd_vs_nzs_et"]["rms_error"]["percent"] is not None]
    w(f"Against the event-triggered nzs-et, acd's team cost is {_span(et)} and its RMS error {_span(et_err)} "
      "over the map: the held command's cost, as in Table 1, not cooperation.")
    w("")
    L.extend(_by_beta(data))
    L.extend(_noise_floor(data))
    if data.get("plots"):
        w("Heatmaps (`--plots DIR`; this run's copies in `docs/figures/map/`): β × payload per frequency and "
          "r_cross/r, * beyond the noise floor.")
        w("")
        for path in data["plots"]:
            name = path.rsplit("/", 1)[-1]
            w(f"![{name.removesuffix('.png').replace('_', ' ')}](figures/map/{name})")
            w("")
    w(closing_note(data))
    w("")
    return L


def _median(values: list[float]) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def _fmt(value: float | None, spec: str = "+.2f") -> str:
    return "n/a" if value is None else format(value, spec)


def _by_beta(data: dict) -> list[str]:
    """Per β (over payloads, frequencies and r_cross/r where nzs has a design): cells compared, cells
    beyond the floor and how many of them acd wins, the median difference, the LQ prediction."""
    L = ["**acd vs nzs by β** (cells where both completed; J = team cost; LQ: the largest J_Nash/J_team "
         "predicted on the arm among those cells)", "",
         "| β | cells | J beyond floor (acd better) | median ΔJ [%] | best ΔJ beyond floor [%] | "
         "RMS beyond floor (acd better) | median ΔRMS [%] | LQ max J_Nash/J_team |",
         "|---|---|---|---|---|---|---|---|"]
    for beta in data["grid"]["beta"]:
        cells = [c for c in data["cells"]
                 if c["beta"] == beta and c["acd_vs_nzs"]["team_cost_j"]["percent"] is not None]
        j = [c["acd_vs_nzs"]["team_cost_j"] for c in cells]
        e = [c["acd_vs_nzs"]["rms_error"] for c in cells]
        jb = [d for d in j if d["beyond_floor"]]
        eb = [d for d in e if d["beyond_floor"]]
        best = min((d["percent"] for d in jb if d["percent"] < 0), default=None)
        ratios = [c["lq"]["ratio_arm"][1] for c in cells if c["lq"]["ratio_arm"] is not None]
        L.append(f"| {beta:g} | {len(cells)} | {len(jb)} ({sum(d['percent'] < 0 for d in jb)}) | "
                 f"{_fmt(_median([d['percent'] for d in j]))} | {_fmt(best)} | "
                 f"{len(eb)} ({sum(d['percent'] < 0 for d in eb)}) | {_fmt(_median([d['percent'] for d in e]))} | "
                 f"{_fmt(max(ratios, default=None), '.4f')} |")
    L.append("")
    return L


def _noise_floor(data: dict) -> list[str]:
    """What the floor is made of, per β: the seeds' spread against the integration's change."""
    parts = []
    for beta in data["grid"]["beta"]:
        d = [c["acd_vs_nzs"]["team_cost_j"] for c in data["cells"]
             if c["beta"] == beta and c["acd_vs_nzs"]["team_cost_j"]["percent"] is not None]
        spread = _median([x["seed_spread"] for x in d])
        substep = _median([x["substep_change"] for x in d if x["substep_change"] is not None])
        parts.append(f"β = {beta:g}: seed spread {_fmt(spread, '.2f')}, integration change {_fmt(substep, '.2f')}")
    return [f"**The noise floor's parts** (medians over cells, team cost J, percentage points): {'; '.join(parts)}. "
            "The rig's only random sensor is the link-side torque sensor (encoders quantise, deterministically); "
            "at β = 0 no measured torque enters the loop, so the seeds run the same trajectory and the floor there "
            "is the integration change alone. That change is not a convergence error: a perturbation of 1e-7 rad "
            "(4 against 20 plant steps per cycle) moves the difference as much as one of 1e-6 rad (1 against 4), "
            "so it is the sensitivity of a 10 s learning run to any perturbation, one sample of it per cell.", ""]


def closing_note(data: dict) -> str:
    cells = data["cells"]
    b = data["beyond_floor"]
    cost, err = b["team_cost_j"], b["rms_error"]
    stopped = sorted({c["cross_ratio"] for c in cells if c["controllers"]["nzs"]["stopped"]})
    compared = sum(c["acd_vs_nzs"]["team_cost_j"]["percent"] is not None for c in cells)
    text = (f"**Closing note.** Of the {len(cells)} cells, {compared} have acd and nzs both completed on every seed. "
            f"acd's team cost differs from nzs's beyond the noise floor in {cost['cells']} of them, "
            f"lower in {cost['acd_better']}"
            + (f" (at best {cost['best_percent']:+.2f} %)" if cost["best_percent"] is not None else "")
            + f"; its RMS error in {err['cells']} cells, lower in {err['acd_better']}"
            + (f" (at best {err['best_percent']:+.2f} %)" if err["best_percent"] is not None else "") + ".")
    beyond = [c for c in cells if c["acd_vs_nzs"]["team_cost_j"]["beyond_floor"]
              and c["acd_vs_nzs"]["team_cost_j"]["percent"] < 0]
    if beyond:
        best = min(beyond, key=lambda c: c["acd_vs_nzs"]["team_cost_j"]["percent"])
        lq = best["lq"]["ratio_arm"]
        text += (f" The largest gain is at β = {best['beta']:g}, payload ×{best['payload']:g}, "
                 f"{best['frequency_hz']:g} Hz, r_cross/r = {best['cross_ratio']:g}, where the LQ limit predicts "
                 + ("no Nash feedback" if lq is None else f"J_Nash/J_team = {lq[0]:.4f}–{lq[1]:.4f}") + ".")
    ratios = [c["lq"]["ratio_arm"][1] for c in cells if c["lq"]["ratio_arm"] is not None]
    floors = [c["acd_vs_nzs"]["team_cost_j"]["noise_floor"] for c in cells
              if c["acd_vs_nzs"]["team_cost_j"]["noise_floor"] is not None]
    if ratios and floors:
        text += (f" The LQ limit predicts at most {100 * (max(ratios) - 1):.1f} % in team cost for the Nash "
                 f"design over the cooperative one anywhere on the map, against a median noise floor of "
                 f"{_median(floors):.1f} percentage points: a gain of the predicted size is below what 10 s runs "
                 "of learning critics resolve here, and the cells beyond the floor go both ways.")
    if stopped:
        text += (" With r_cross/r = " + ", ".join(f"{x:g}" for x in stopped) + " nzs safe-stops (its critic "
                 "diverges) where the LQ best-response iteration finds no Nash feedback either: each player paying "
                 "that much for the other's effort leaves no stabilising non-zero-sum design to compare with.")
    return text
