"""`mus-hil experiment table1|robustness|variants|map`: the paper's comparison on the simulated rig."""

from __future__ import annotations

import argparse
import os
import sys
import time

from mus_hil.cli.options import (add_junit_option, add_rig_options, integer_in, load_whole_rig,
                                 non_negative_float, positive_float, write_json)
from mus_hil.cli.simulator import load_simulator
from mus_hil.control import CONTROLLERS
from mus_hil.control.critic_settings import CRITIC_INPUTS, ZDOT_SOURCES
from mus_hil.errors import ConfigError
from mus_hil.plotting import plot_directory
from mus_hil.experiments import coupling_map, robustness, table1, variants
from mus_hil.experiments.campaign import CAMPAIGN_EXTRA, CampaignRun, Engine, dask_available, run_campaign
from mus_hil.experiments.cases import resolve
from mus_hil.experiments.progress import ProgressBar


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's Table 1 and figures; robustness, variants, the coupling map",
        description="Every controller on the same simulated rig, trajectory, seed and duration.")
    sub = parser.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    t1 = sub.add_parser("table1", help="RMS error and torque of every controller (the paper's Table 1)")
    _common(t1, default_duration=20.0, default_controllers=table1.DEFAULT_CONTROLLERS)
    t1.add_argument("--plots", type=_path, default=None, help="write PNG figures (paper Figs 3-8) to this directory")
    t1.set_defaults(func=run_table1)
    rb = sub.add_parser("robustness", help="each controller under friction, payload, noise, collision, frame loss")
    _common(rb, default_duration=20.0, default_controllers=table1.DEFAULT_CONTROLLERS)
    rb.add_argument("--cases", default=",".join(robustness.CASES),
                    help=f"comma-separated cases (default: all: {','.join(robustness.CASES)})")
    rb.set_defaults(func=run_robustness)
    va = sub.add_parser("variants", help="acd and nzs under each critic design decision (docs/results.md)")
    _common(va, default_duration=20.0)
    va.add_argument("--variants", default=",".join(variants.VARIANTS),
                    help=f"comma-separated variants (default: all: {','.join(variants.VARIANTS)})")
    va.add_argument("--substeps", type=_substeps, default=None,
                    help="plant integration steps per control cycle (default: the simulator's, one per 1 ms): "
                         "the integration part of the noise floor")
    va.set_defaults(func=run_variants)
    mp = sub.add_parser("map", help="the coupling map: acd vs nzs and nzs-et over beta, payload, frequency, "
                                    "r_cross/r (on Dask, resumable)")
    _common(mp, default_duration=coupling_map.FULL.duration, controllers=False)
    mp.add_argument("--quick", action="store_true",
                    help="the small map: beta 0,1 x payload 1,3 x 0.5,1.5 Hz x r_cross/r 1 x seeds 1,2")
    for option, what in (("--beta", "JTF shares beta"), ("--payload", "payload scales"),
                         ("--frequency", "trajectory frequencies in Hz"), ("--cross", "ratios r_cross/r")):
        mp.add_argument(option, type=_number_list, default=None, metavar="LIST",
                        help=f"comma-separated {what} (default: the full map's, or --quick's)")
    mp.add_argument("--seeds", type=_seed_list, default=None, metavar="LIST",
                    help="comma-separated sensor-noise seeds (default: 1-5, --quick 1,2)")
    mp.add_argument("--cache", type=_path, default=_path("runs/map-cache"),
                    help="directory of finished runs; a rerun does only the missing ones (default: runs/map-cache)")
    mp.add_argument("--plots", type=_path, default=None, help="write the heatmap PNGs to this directory")
    mp.set_defaults(func=run_map)


def _path(text: str):
    from pathlib import Path
    return Path(text)


def _common(parser: argparse.ArgumentParser, *, default_duration: float,
            default_controllers: str = "nzs,acd,pd,oracle", controllers: bool = True) -> None:
    add_rig_options(parser)
    if controllers:
        parser.add_argument("--controllers", default=default_controllers,
                            help=f"comma-separated controllers (default: {default_controllers})")
    parser.add_argument("--mode", default="direct", choices=("direct", "lockstep"),
                        help="direct (in memory) or lockstep over the virtual bus; same numbers (default: direct)")
    parser.add_argument("--duration", type=positive_float, default=default_duration,
                        help=f"tracking time in seconds (default: {default_duration:g})")
    parser.add_argument("--seed", type=_seed, default=None, help="sensor-noise seed (default: the rig's)")
    parser.add_argument("--critic-input", choices=CRITIC_INPUTS, default=None,
                        help="critic input of acd and nzs: filtered s = Ė + λE, or the paper's velocity "
                             "error Ė (default: the rig's, filtered)")
    parser.add_argument("--zdot", choices=ZDOT_SOURCES, default=None,
                        help="ż in the critic's Hamiltonian: nominal-model prediction or measured (default: model)")
    parser.add_argument("--learning-rate", type=non_negative_float, default=None,
                        help="critic learning rate of acd and nzs (default: the rig's, 0.82)")
    parser.add_argument("--critic-set", action="append", default=[], metavar="KEY=VALUE",
                        help="set a [controller.acd]/[controller.nzs] key for both (TOML value), "
                             "e.g. --critic-set filter_lambda=[100.0,100.0]; repeatable")
    parser.add_argument("--workers", type=_workers, default=None,
                        help="workers of the local Dask cluster (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 (default: a local one)")
    parser.add_argument("--serial", action="store_true", help="run every case in this process, without Dask")
    parser.add_argument("--json", type=_path, default=None, help="write the results as JSON to this file")
    add_junit_option(parser)


_seed = integer_in(0)
_workers = integer_in(1, 1024)


def _number_list(text: str) -> tuple[float, ...]:
    values = []
    for item in text.split(","):
        values.append(non_negative_float(item.strip()))
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers: {text!r}")
    return tuple(dict.fromkeys(values))


def _seed_list(text: str) -> tuple[int, ...]:
    return tuple(dict.fromkeys(_seed(item.strip()) for item in text.split(",")))
_substeps = integer_in(1, 1000)


def _controllers(text: str) -> list[str]:
    return _names(text, CONTROLLERS, "--controllers", "controller")


def _controller_settings(args) -> dict:
    values = {}
    if args.critic_input is not None:
        values["critic_input"] = args.critic_input
    if args.zdot is not None:
        values["zdot"] = args.zdot
    if args.learning_rate is not None:
        values["learning_rate"] = args.learning_rate
    for item in args.critic_set:
        key, value = _key_value(item)
        values[key] = value
    return {"acd": dict(values), "nzs": dict(values)} if values else {}


def _key_value(item: str) -> tuple[str, object]:
    import tomllib
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--critic-set {item!r}: expected KEY=VALUE")
    try:
        return key, tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return key, text.strip()           # a bare word: a string value
    except RecursionError:
        raise ConfigError(f"--critic-set {item!r}: value nested too deeply") from None


def _prepare(args, controllers_text: str | None = None):
    load_simulator()                                # no simulator: one clear error before any run
    rig = load_whole_rig(args.rig)
    from mus_hil.protocol import Protocol
    Protocol.load(rig.dbc_path(args.dbc), rig.node_ids)   # bad DBC: one clear error here, not in a worker
    controllers = _controllers(controllers_text or args.controllers)
    settings = _controller_settings(args)
    from mus_hil.experiments.cases import RunSpec, prepare_rig
    for name in controllers:                        # bad controller settings: fail before any run
        CONTROLLERS[name](prepare_rig(RunSpec(name, rig_path=resolve(args.rig), controller_settings=settings)))
    seed = args.seed if args.seed is not None else rig.seed
    return rig, controllers, settings, seed


def run_table1(args: argparse.Namespace) -> int:
    rig, controllers, settings, seed = _prepare(args)
    if args.plots is not None:                      # an unusable plot directory fails before the runs
        plot_directory(args.plots)
    specs = table1.table1_specs(controllers, mode=args.mode, duration=args.duration, seed=seed,
                                rig_path=resolve(args.rig), dbc_path=resolve(args.dbc),
                                controller_settings=settings)
    results, data = _run_and_summarise(args, table1, specs, rig, settings, seed)
    if args.plots is not None:
        from mus_hil.experiments.plots import write_plots
        files = write_plots({r["controller"]: r for r in results}, args.plots)
        data["plots"] = files
        print(f"plots: {len(files)} PNG files in {args.plots}", file=sys.stderr)
    write_json(args.json, data)
    return 0 if all(r["completed"] for r in results) else 1


def _names(text: str, known: dict, option: str, what: str = "name") -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in known]
    if not names or unknown:
        raise ConfigError(f"{option}: unknown {what} {unknown[0] if unknown else text!r}; "
                          f"choose from {', '.join(known)}")
    return names


def run_variants(args: argparse.Namespace) -> int:
    rig, _, settings, seed = _prepare(args)
    names = _names(args.variants, variants.VARIANTS, "--variants")
    specs = variants.variant_specs(names, mode=args.mode, duration=args.duration, seed=seed,
                                   rig_path=resolve(args.rig), dbc_path=resolve(args.dbc),
                                   controller_settings=settings, substeps=args.substeps, modules=len(rig.modules))
    _, data = _run_and_summarise(args, variants, specs, rig, settings, seed)
    data["substeps"] = args.substeps
    write_json(args.json, data)
    return 0


def run_robustness(args: argparse.Namespace) -> int:
    rig, controllers, settings, seed = _prepare(args)
    cases = _names(args.cases, robustness.CASES, "--cases")
    specs = robustness.robustness_specs(controllers, cases, mode=args.mode, duration=args.duration, seed=seed,
                                        rig_path=resolve(args.rig), dbc_path=resolve(args.dbc),
                                        controller_settings=settings)
    _, data = _run_and_summarise(args, robustness, specs, rig, settings, seed)
    write_json(args.json, data)
    return 0


def _engine(args: argparse.Namespace) -> Engine:
    """Serial with --serial; else Dask (a local cluster, or --scheduler). Without Dask installed and
    neither --workers nor --scheduler asked for, serially with a note."""
    if args.serial:
        if args.workers is not None or args.scheduler is not None:
            raise ConfigError("--serial runs in this process: it takes neither --workers nor --scheduler")
        return Engine(serial=True)
    if args.scheduler is not None and args.workers is not None:
        raise ConfigError("--workers sizes the local cluster: not with --scheduler")
    if not dask_available():
        if args.workers is not None or args.scheduler is not None:
            raise ConfigError(CAMPAIGN_EXTRA)
        print("note: dask.distributed is not installed (pip install 'mus-hil[campaign]'): running serially",
              file=sys.stderr)
        return Engine(serial=True)
    engine = Engine(workers=args.workers, scheduler=args.scheduler)
    engine.check()
    return engine


def _campaign(title: str, specs, engine: Engine, cache=None) -> CampaignRun:
    """Run specs on the engine with a progress bar; one closing line with the throughput and the load."""
    bar: dict = {}

    def start(total: int, cached: int) -> None:
        bar["bar"] = ProgressBar(title, total, cached, engine.describe())

    run = run_campaign(specs, load_simulator(), engine, cache=cache, on_start=start,
                       on_result=lambda spec, result: bar["bar"].update(result["completed"]))
    bar["bar"].close()
    rate = f", {60 * run.computed / run.wall_time_s:.1f} runs/min" if run.computed and run.wall_time_s > 0 else ""
    run.load_average = _load()
    print(f"campaign: {len(specs)} runs ({run.computed} computed, {run.cached} cached) in {run.wall_time_s:.1f} s "
          f"on {run.engine}{rate}; load average {run.load_average}", file=sys.stderr)
    return run


def _load() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def _run_and_summarise(args: argparse.Namespace, experiment, specs, rig, settings, seed) -> tuple[list[dict], dict]:
    """Run an experiment's specs, summarise them with its module, print its table and the wall time."""
    started = time.monotonic()
    results = _campaign(f"{args.experiment}", specs, _engine(args)).results
    data = experiment.summarise(results, mode=args.mode, duration=args.duration, seed=seed, rig=rig.name,
                                controller_settings=settings)
    print(experiment.format_table(data))
    print(f"wall time {time.monotonic() - started:.1f} s", file=sys.stderr)
    _junit(args, results)
    return results, data


def _grid(args: argparse.Namespace) -> coupling_map.Grid:
    base = coupling_map.QUICK if args.quick else coupling_map.FULL
    grid = coupling_map.Grid(betas=args.beta or base.betas, payloads=args.payload or base.payloads,
                             frequencies=args.frequency or base.frequencies,
                             cross_ratios=args.cross or base.cross_ratios, seeds=args.seeds or base.seeds,
                             duration=args.duration)
    if any(b > 1.0 for b in grid.betas):
        raise ConfigError(f"--beta: the JTF share is in [0, 1]: {max(grid.betas):g}")
    if any(p <= 0.0 for p in grid.payloads):
        raise ConfigError("--payload: payload scales must be > 0")
    if any(f <= 0.0 for f in grid.frequencies):
        raise ConfigError("--frequency: frequencies must be > 0")
    return grid


def run_map(args: argparse.Namespace) -> int:
    rig, _, settings, _ = _prepare(args, ",".join(coupling_map.CONTROLLERS))
    grid = _grid(args)
    engine = _engine(args)
    if args.plots is not None:
        plot_directory(args.plots)
    from mus_hil.experiments.case_cache import CaseCache
    cache = CaseCache(args.cache)
    rig_path, dbc_path = resolve(args.rig), resolve(args.dbc)
    specs = coupling_map.map_specs(grid, mode=args.mode, rig_path=rig_path, dbc_path=dbc_path,
                                   controller_settings=settings)
    lq = coupling_map.lq_predictions(rig_path, settings, grid)
    run = _campaign("map", specs, engine, cache)
    results = run.results
    data = coupling_map.summarise(specs, results, grid, mode=args.mode, rig=rig.name,
                                  controller_settings=settings, lq=lq)
    data["campaign"] = {"runs": len(specs), "computed": run.computed, "cached": run.cached,
                        "wall_time_s": run.wall_time_s, "engine": run.engine, "load_average": run.load_average}
    print(coupling_map.format_table(data))
    if args.plots is not None:
        from mus_hil.experiments.map_plots import write_map_plots
        data["plots"] = write_map_plots(data, args.plots)
        print(f"plots: {len(data['plots'])} PNG files in {args.plots}", file=sys.stderr)
    _junit(args, results)
    write_json(args.json, data)
    return 0


def _junit(args: argparse.Namespace, results: list[dict]) -> None:
    """One case per run (case / controller), failed when the run did not complete."""
    if args.junit is None:
        return
    from mus_hil.junit import Case, write_junit
    cases = []
    for r in results:
        output = (f"rms error {r.get('rms_error_rad')} rad, rms torque {r.get('rms_torque_nm')} N*m"
                  if r["completed"] else "")
        cases.append(Case(f"experiment.{args.experiment}.{r['case']}", r["controller"],
                          None if r["completed"] else f"stopped: {r['reason']}", r.get("wall_time_s", 0.0), output))
    write_junit(args.junit, f"mus-hil experiment {args.experiment}", cases)
