"""The bench's text table: each figure, its reference, the ratio; then the targets."""

from __future__ import annotations


def _num(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != value:
            return "nan"
        return f"{value:.{digits}g}" if abs(value) < 1e5 else f"{value:,.0f}"
    return str(value)


def _rows(f: dict) -> list[tuple[str, str, str, str]]:
    rows = [
        ("frame encode [us/frame]", _num(f["encode_us"]), f"struct {_num(f['encode_struct_us'])}",
         _num(f["encode_vs_struct"])),
        ("frame decode [us/frame]", _num(f["decode_us"]), f"struct {_num(f['decode_struct_us'])}",
         _num(f["decode_vs_struct"])),
        ("  cantools encode / decode [us]", f"{_num(f['encode_cantools_us'])} / {_num(f['decode_cantools_us'])}",
         "", ""),
    ]
    for name, us in f["step_us"].items():
        rows.append((f"control step {name} [us]", _num(us), f"cycle {_num(f['step_reference_us'])}",
                     _num(f["step_share_of_cycle"][name])))
    rows.append(("plant step [us/cycle]", _num(f["plant_step_us"]), f"cycle {_num(f['plant_step_reference_us'])}",
                 _num(f["plant_step_share_of_cycle"])))
    rows.append(("  in Python (a single run)", _num(f.get("plant_step_python_us")), "", ""))
    rows += _loop_rows(f, ("direct", "direct_acd"))
    rows.append(("floor cycle [us/cycle]", _num(f.get("floor_cycle_us")),
                 f"its plant {_num(f.get('floor_plant_us'))}", f"direct / floor {_num(f.get('direct_vs_floor'))}"))
    rows += _loop_rows(f, ("virtual", "bridge", "vcan"))
    for q in ("p50", "p99", "max"):
        rows.append((f"realtime lateness {q} [us]", _num(f[f"latency_{q}_us"]),
                     f"bare loop {_num(f[f'bare_latency_{q}_us'])}", ""))
    rows.append(("realtime adds to bare p50", f"{_num(f['latency_added_us'])} us",
                 f"{_num(f['latency_added_percent'])} %", ""))
    for q in ("p50", "p99", "max"):
        rows.append((f"realtime SYNC -> command {q} [us]", _num(f[f"realtime_sync_to_command_{q}_us"]),
                     f"cycle {_num(f['step_reference_us'])}", ""))
    rows.append(("thread hand-off, virtual bus [us/frame]", _num(f["virtual_bus_handoff_us"]),
                 f"queue.Queue {_num(f['queue_handoff_us'])}", _num(f["virtual_bus_vs_queue"])))
    rows.append(("realtime deadline misses", _num(f["realtime_deadline_misses"]),
                 f"of {_num(f['latency_cycles'])} cycles", _num(f["realtime_miss_fraction"])))
    rows.append(("recorder [frames/s]", _num(f["recorder_frames_per_s"]),
                 f"bare mcap {_num(f['recorder_reference_frames_per_s'])}", _num(f["recorder_vs_bare_writer"])))
    rows.append(("recorder drops", _num(f["recorder_drops"]), f"{_num(f['recorder_offered_frames_per_s'])} frames/s "
                 "offered, and unpaced", ""))
    rows.append(("recorded realtime run: drops", _num(f["recorded_realtime_drops"]),
                 f"{_num(f['recorded_realtime_achieved_frames_per_s'])} frames/s offered beside it", ""))
    rows.append(("recorded realtime run: misses", _num(f["recorded_realtime_deadline_misses"]),
                 f"SYNC -> command p99 {_num(f['recorded_realtime_sync_to_command_p99_us'])} us",
                 _num(f["recorded_realtime_miss_fraction"])))
    rate = f.get("busload_rate_hz", 1000.0)
    at = "1 kHz" if rate == 1000.0 else f"{rate:g} Hz"       # the rig's control rate
    rows.append((f"bus load worst case @{at} [%]", _num(f["busload_percent"]),
                 f"budget {_num(f['busload_reference_percent'])}", _num(f["busload_vs_budget"])))
    rows.append(("  observed in a run [%]", _num(f["busload_observed_percent"]), "", ""))
    return rows


def _loop_rows(f: dict, links: tuple[str, ...]) -> list[tuple[str, str, str, str]]:
    rows = []
    for link in links:
        cpu = f[f"{link}_cpu_x_realtime"]
        rows.append((f"lockstep {link} [us/cycle]", _num(f[f"{link}_cycle_us"]),
                     f"x real time {_num(f[f'{link}_x_realtime'])}" + (f" (cpu {_num(cpu)})" if cpu else ""),
                     f"vs direct {_num(f[f'{link}_vs_direct'])}"))
    return rows


def _target_lines(result: dict) -> list[str]:
    rows = []
    for t in result["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        shown = f"{t['shown']} {_num(t['shown_value'])}" if t.get("shown") else ""
        note = result["notes"].get(t["figure"], "")
        rows.append((t["figure"], t["target"], _num(t["value"]), verdict, shown,
                     f"vs {t['reference']}: {t['means']}" + (f" ({note})" if note else "")))
    if not rows:
        return []
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    return ["  " + "  ".join(cell.ljust(w) if i != 2 else cell.rjust(w) for i, (cell, w) in
                             enumerate(zip(row, widths))) + "  " + row[5] for row in rows]


def format_report(result: dict) -> str:
    f = result["figures"]
    body = _loop_rows(f, ("direct", "vcan")) if result.get("parts") == "vcan" else _rows(f)
    rows = [("figure", "value", "reference", "ratio")] + body
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    lines.append("")
    lines.append("targets (the project's own; each a ratio to its reference in this run):")
    lines += _target_lines(result)
    for key, note in result["notes"].items():
        if key not in {t["figure"] for t in result["targets"]}:
            lines.append(f"  note: {key}: {note}")
    m = result["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cpus']} cpus, {m['memory_gib']} GiB, Python {m['python']}; "
                 f"load {m['load_average_before']} -> {m['load_average_after']}; "
                 f"bench took {result['bench_seconds']:.1f} s")
    if m.get("emulated"):
        lines.append(f"EMULATED: every figure above was measured on {m['emulated']}, 10-30x slower than the "
                     "host: it shows that each path works, not how fast it is on real hardware")
    return "\n".join(lines)
