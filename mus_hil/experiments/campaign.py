"""Run a campaign's experiment runs on Dask (dask.distributed), or serially in this process.

A local cluster (one single-threaded worker process per core, bound to 127.0.0.1) unless the
address of an existing scheduler is given. Every run is deterministic in its RunSpec, so where
it runs changes nothing: the results equal a serial run's. A worker lost mid-run is not fatal:
the scheduler hands its runs to another worker (a run that kills ALLOWED_FAILURES workers is
given up, and the campaign with it). Finished runs go to the cache as they arrive.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

from mus_hil.errors import ConfigError
from mus_hil.experiments.case_cache import CaseCache
from mus_hil.experiments.cases import RunSpec, run_case
from mus_hil.simulation import Simulator

ALLOWED_FAILURES = 3                # workers a run may take down before it counts as failed
SCHEDULER_TIMEOUT_S = 10.0
CLUSTER_CLOSE_TIMEOUT_S = 30.0
# A campaign of at least this many runs tells the simulator so (it then compiles its plant, which
# costs ~1 s per process and saves ~8 µs per cycle).
MANY_RUNS = 20
CAMPAIGN_EXTRA = "dask.distributed is needed for campaigns (pip install 'mus-hil[campaign]'), or use --serial"


@dataclass(frozen=True)
class Engine:
    """Where the runs go: serial (this process), a local Dask cluster, or an existing scheduler."""

    serial: bool = False
    workers: int | None = None      # local cluster size; None: every core
    scheduler: str | None = None    # address of an existing Dask scheduler

    def describe(self) -> str:
        if self.serial:
            return "serial"
        if self.scheduler:
            return f"Dask scheduler {self.scheduler}"
        return f"local Dask cluster, {self.local_workers()} workers"

    def check(self) -> None:
        """One clear error now, before any run, for an engine that cannot start."""
        if self.serial:
            return
        if not dask_available():
            raise ConfigError(CAMPAIGN_EXTRA)
        if self.scheduler:
            _probe(self.scheduler)

    def local_workers(self) -> int:
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


@dataclass
class CampaignRun:
    results: list[dict]
    computed: int
    cached: int
    wall_time_s: float
    engine: str
    load_average: str = ""          # the machine's load average at the end, as the CLI reports it


Progress = Callable[[RunSpec, dict], None]


def run_campaign(specs: list[RunSpec], simulator: Simulator, engine: Engine, *, cache: CaseCache | None = None,
                 on_result: Progress | None = None, on_start: Callable[[int, int], None] | None = None
                 ) -> CampaignRun:
    """Every spec's result, in the order of specs; cached ones are not run again.

    on_start(total, cached) before the first run, on_result(spec, result) after each computed run.
    """
    started = time.monotonic()
    results: list[dict | None] = [None] * len(specs)
    if cache is not None:
        for i, spec in enumerate(specs):
            results[i] = cache.load(spec)
    missing = [i for i, r in enumerate(results) if r is None]
    if on_start:
        on_start(len(specs), len(specs) - len(missing))

    def finished(i: int, result: dict) -> None:
        results[i] = result
        if cache is not None:
            cache.store(specs[i], result)
        if on_result:
            on_result(specs[i], result)

    many = len(missing) >= MANY_RUNS
    if missing:
        if engine.serial:
            if many:
                simulator.expect_many_runs()
            for i in missing:
                finished(i, run_case(specs[i], simulator))
        else:
            _run_on_dask([(i, specs[i]) for i in missing], simulator, engine, finished, many)
    return CampaignRun(results=results, computed=len(missing), cached=len(specs) - len(missing),  # type: ignore[arg-type]
                       wall_time_s=time.monotonic() - started, engine=engine.describe())


def _run_in_worker(spec: RunSpec, simulator: Simulator, many: bool) -> dict:
    """run_case in a Dask worker, which runs a share of the campaign's cases."""
    if many:
        simulator.expect_many_runs()
    return run_case(spec, simulator)


def _run_on_dask(work: list[tuple[int, RunSpec]], simulator: Simulator, engine: Engine,
                 finished: Callable[[int, dict], None], many: bool) -> None:
    try:
        import dask
        from distributed import as_completed
    except ModuleNotFoundError:
        raise ConfigError(CAMPAIGN_EXTRA) from None
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        client, cluster = _connect(engine)
        try:
            futures = {client.submit(_run_in_worker, spec, simulator, many, pure=False, key=f"run-{i}-{spec.case}-"
                                     f"{spec.controller}-{time.monotonic_ns()}"): i for i, spec in work}
            for future in as_completed(futures):
                finished(futures[future], future.result())
        finally:
            client.close(timeout=CLUSTER_CLOSE_TIMEOUT_S)
            if cluster is not None:
                cluster.close(timeout=CLUSTER_CLOSE_TIMEOUT_S)


def _probe(address: str) -> None:
    """A TCP scheduler address that accepts no connection: one clear error before a client starts its
    event loop for it."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port
    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls"):
            return
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise ConfigError(f"--scheduler {address}: not a Dask scheduler address ({exc})") from None
    try:
        socket.create_connection((host, port), timeout=SCHEDULER_TIMEOUT_S).close()
    except OSError as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach a Dask scheduler there ({exc})") from None


def _connect(engine: Engine):
    """(client, cluster or None): a client of the given scheduler, else of a new local cluster."""
    from distributed import Client, LocalCluster
    if engine.scheduler:
        _probe(engine.scheduler)
        try:
            return Client(engine.scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {engine.scheduler}: cannot reach a Dask scheduler there "
                              f"({type(exc).__name__}: {exc})") from None
    with warnings.catch_warnings():
        # The scheduler's HTTP endpoint moves to a free port when 8787 is taken (loopback either way).
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        cluster = LocalCluster(n_workers=engine.local_workers(), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise
