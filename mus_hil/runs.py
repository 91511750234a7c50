"""Wiring a run together: direct link, or simulator and controller on a bus in one process."""

from __future__ import annotations

import time
from contextlib import ExitStack
from dataclasses import dataclass

from mus_hil.control import make_controller
from mus_hil.cpu_affinity import one_cpu
from mus_hil.drives import JointDrive, make_drive
from mus_hil.errors import ConfigError, MusHilError
from mus_hil.fault_injection import FaultInjectingPort, FaultSettings, injected_counts
from mus_hil.ports import DirectLink, Port, TappedPort
from mus_hil.protocol import Protocol
from mus_hil.rig import RigConfig
from mus_hil.run_digest import CycleDigest
from mus_hil.session import ControllerSession, RunResult, SessionObserver
from mus_hil.simulation import SimOverrides, Simulator
from mus_hil.status_line import Observers
from mus_hil.transport import FAULT_OPTIONS, BusPort, open_bus, parse_bus_spec, shutdown_quietly


@dataclass
class RunOptions:
    controller: str = "pd"
    mode: str = "lockstep"          # lockstep | realtime | direct
    duration: float = 10.0
    bus: str | None = None          # direct mode uses only its fault options (drop=, seed=, ...)
    allow_actuation: bool = False
    digest: bool = True             # the run's determinism digest (about 7 % of a direct cycle's CPU)


def _open_controller_bus(spec, rig: RigConfig, drive: JointDrive, mode: str):
    """The controller's bus, without fault options (those wrap its Port, so the link reports what
    it lost: see _controller_port), receiving only the drive family's ids (a kernel filter on
    SocketCAN). A periodic SYNC task sends from this very bus: on SocketCAN the kernel loops those
    frames back to our raw socket; elsewhere we must receive our own frames."""
    own = mode == "realtime" and rig.realtime.sync == "periodic" and spec.interface != "socketcan"
    return open_bus(spec.without_faults(), receive_own_messages=own, receive_ids=drive.receive_ids())


def _controller_port(bus, spec) -> Port:
    """The controller's Port on its bus, with the spec's fault injection on top (seeded, same
    decisions as in direct mode)."""
    port: Port = BusPort(bus, spec.without_faults().text)
    faults = _direct_faults(spec.text)
    return FaultInjectingPort(port, faults) if faults is not None else port


def run_simulated(rig: RigConfig, protocol: Protocol, options: RunOptions, *, simulator: Simulator,
                  observer: SessionObserver | None = None, tap=None, overrides: SimOverrides | None = None,
                  session_hook=None) -> RunResult:
    """Simulator and controller in this process: in memory (direct) or over a virtual bus."""
    law = make_controller(options.controller, rig)
    if options.mode == "direct":
        arm = simulator.arm(rig, protocol, "lockstep", overrides)
        link: Port = DirectLink(arm, clock=lambda: arm.sim_time)
        faults = _direct_faults(options.bus)
        if faults is not None:
            link = FaultInjectingPort(link, faults)
        port = link if tap is None else TappedPort(link, tap, clock=lambda: arm.sim_time)
        session = ControllerSession(port, protocol, rig, law, mode="lockstep", duration=options.duration,
                                    observer=observer, drive=make_drive(rig, protocol))
        result = _run_session(session, link, session_hook, options.digest)
        if result.timing:
            # The session runs its lockstep cycle over the in-memory link; the timing names the run's mode.
            result.timing["mode"] = "direct"
        return result

    spec = parse_bus_spec(options.bus or rig.bus)
    if not spec.is_virtual:
        raise ConfigError(f"demo runs the simulated arm and must not use a real bus ({spec.text}); "
                          "use virtual:NAME, socketcan:vcanN or a loopback remote: bridge")
    arm = simulator.arm(rig, protocol, options.mode, overrides)
    drive = make_drive(rig, protocol)
    with ExitStack() as stack:
        # Realtime in one process too: the threads still take turns under the GIL, and on one CPU a
        # hand-off is a context switch instead of a cross-CPU wake-up (SYNC -> feedback p50 ~190
        # instead of ~250 µs, deadline misses ~0.1-0.4 % instead of 0.4-1 % on the 2-vCPU reference
        # machine; docs/deploy.md).
        # Not with python-can's periodic-SYNC thread (sync = "periodic" off SocketCAN): a third thread
        # on that CPU starves it.
        # Nor with the kernel's (sync "auto" on SocketCAN): its frames reach us through the softirq of
        # a CPU, which two SCHED_FIFO threads pinned there can starve (seen under emulation).
        periodic = rig.realtime.sync == "periodic" or (rig.realtime.sync == "auto" and spec.interface == "socketcan")
        if options.mode == "lockstep" or (options.mode == "realtime" and not rig.realtime.cpus and not periodic):
            stack.enter_context(one_cpu())     # first in, last out: the simulator thread inherits it
        sim_bus = open_bus(spec.without_faults(),      # faults once per frame: on the controller's side
                           receive_ids=drive.receive_ids())      # the family's ids (a kernel filter)
        stack.callback(shutdown_quietly, sim_bus)
        ctrl_bus = _open_controller_bus(spec, rig, drive, options.mode)
        stack.callback(shutdown_quietly, ctrl_bus)
        served = simulator.serve(BusPort(sim_bus, spec.text), arm)
        stack.callback(served.stop)
        result = _session_on_bus(ctrl_bus, spec, drive, rig, law, options, observer, tap, session_hook)
        if isinstance(served.error, MusHilError):
            raise served.error
        if served.error is not None:        # a defect of the simulator: the CLI's internal error (exit 70)
            raise RuntimeError(f"firmware simulator failed: {served.error!r}") from served.error
        return result


def controller_bus_spec(rig: RigConfig, options: RunOptions):
    """The bus `run` will use; a real one only with --allow-actuation (it moves a real arm)."""
    spec = parse_bus_spec(options.bus or rig.bus)
    if not spec.is_virtual and not options.allow_actuation:
        raise ConfigError(f"{spec.text} is not a virtual bus: running the controller there moves a real "
                          "arm. Pass --allow-actuation to confirm.")
    return spec


def run_on_bus(rig: RigConfig, protocol: Protocol, options: RunOptions, *,
               observer: SessionObserver | None = None, tap=None, session_hook=None) -> RunResult:
    """The controller alone on a bus (separate firmware-sim process, or the real rig)."""
    spec = controller_bus_spec(rig, options)
    law = make_controller(options.controller, rig)
    drive = make_drive(rig, protocol)
    bus = _open_controller_bus(spec, rig, drive, options.mode)
    try:
        return _session_on_bus(bus, spec, drive, rig, law, options, observer, tap, session_hook)
    finally:
        shutdown_quietly(bus)


def _session_on_bus(bus, spec, drive: JointDrive, rig: RigConfig, law, options: RunOptions,
                    observer: SessionObserver | None, tap, session_hook) -> RunResult:
    """Run the controller session on an open bus (frames shown to `tap` on the wall clock)."""
    link = port = _controller_port(bus, spec)
    if tap is not None:
        port = TappedPort(port, tap, clock=time.time)
    session = ControllerSession(port, None, rig, law, mode=options.mode, duration=options.duration,
                                observer=observer, drive=drive)
    return _run_session(session, link, session_hook, options.digest)


def _run_session(session: ControllerSession, link, session_hook, with_digest: bool) -> RunResult:
    """Run it (with its determinism digest); the link's injected-fault counts join its counters."""
    digest = CycleDigest() if with_digest else None
    if digest is not None:
        session.observer = Observers(session.observer, digest)
    if session_hook:
        session_hook(session)
    result = session.run()
    result.digest = digest.hexdigest() if digest is not None else ""
    result.counters.update(injected_counts(link))
    return result


def _direct_faults(bus: str | None) -> FaultSettings | None:
    """Fault options of a bus spec, for the in-memory link of direct mode."""
    if not bus:
        return None
    spec = parse_bus_spec(bus)
    if not any(k in spec.options for k in FAULT_OPTIONS):
        return None
    return FaultSettings.from_options(spec.options)
