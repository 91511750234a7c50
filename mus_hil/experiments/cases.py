"""One experiment run as plain data (picklable for worker processes) and its execution."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mus_hil.control.base import ModelCompensation, nominal_modules
from mus_hil.control.critic_settings import read_critic_settings
from mus_hil.control.nzs_et import trigger_summary
from mus_hil.errors import ConfigError
from mus_hil.experiments.trace import TraceObserver
from mus_hil.protocol import Protocol
from mus_hil.rig import RigConfig, load_rig
from mus_hil.runs import RunOptions, run_simulated
from mus_hil.simulation import SimOverrides, Simulator

EXPERIMENT_HEARTBEAT_TIMEOUT_S = 10.0
# A trajectory at another frequency keeps its amplitude unless its peak velocity would pass this share
# of the joint's velocity limit (a node faults at the limit); then the amplitude shrinks to it -- assumption.
PEAK_VELOCITY_SHARE = 0.8


@dataclass(frozen=True)
class TorquePulse:
    """External joint-side torque (a collision): `torque` N·m per joint during [start, start + width)."""

    start: float
    width: float
    torque: tuple[float, ...]

    def __call__(self, t: float) -> tuple[float, ...]:
        if self.start <= t < self.start + self.width:
            return self.torque
        return tuple(0.0 for _ in self.torque)

    def for_joints(self, n: int) -> TorquePulse:
        """The same contact on an arm of n joints: joints beyond the given ones (distal of the contact)
        feel nothing."""
        if n < len(self.torque):
            raise ConfigError(f"the torque pulse names {len(self.torque)} joints; the rig has {n}")
        return dataclasses.replace(self, torque=self.torque + (0.0,) * (n - len(self.torque)))


@dataclass(frozen=True)
class RunSpec:
    controller: str
    mode: str = "direct"
    duration: float = 20.0
    seed: int | None = None
    rig_path: str | None = None
    dbc_path: str | None = None
    controller_settings: dict = field(default_factory=dict)   # {"acd": {"critic_input": ...}, ...}
    friction_scale: float = 1.0
    payload_scale: float = 1.0
    torque_noise_scale: float = 1.0
    pulse: TorquePulse | None = None
    frame_loss: float = 0.0
    frame_loss_seed: int = 1
    case: str = "nominal"
    substeps: int | None = None          # plant integration steps per cycle (None: the simulator's)
    trace_every: int = 10
    frequency: float | None = None       # every joint's trajectory frequency, Hz (None: the rig's)


def prepare_rig(spec: RunSpec) -> RigConfig:
    rig = load_rig(spec.rig_path)
    controller = {k: dict(v) for k, v in rig.controller.items()}
    for name, values in spec.controller_settings.items():
        controller.setdefault(name, {}).update(values)
    # The simulated modules run in this process (direct, lockstep): their heartbeats stop only when the
    # whole process stalls, which on a shared machine says nothing about the controller under test.
    changes: dict = {"controller": controller,
                     "safety": dataclasses.replace(rig.safety, heartbeat_timeout=max(
                         rig.safety.heartbeat_timeout, EXPERIMENT_HEARTBEAT_TIMEOUT_S))}
    if spec.seed is not None:
        changes["seed"] = spec.seed
    if spec.frequency is not None:
        changes["trajectory"] = at_frequency(rig, spec.frequency)
    return dataclasses.replace(rig, **changes)


def at_frequency(rig: RigConfig, frequency: float):
    """The rig's trajectory with every joint at `frequency` Hz, each amplitude capped so the peak
    velocity 2πfA stays at PEAK_VELOCITY_SHARE of the joint's velocity limit."""
    omega = 2 * math.pi * frequency
    amplitude = tuple(min(a, PEAK_VELOCITY_SHARE * m.limits.velocity / omega)
                      for a, m in zip(rig.trajectory.amplitude, rig.modules))
    return dataclasses.replace(rig.trajectory, frequency=(frequency,) * len(rig.trajectory.frequency),
                               amplitude=amplitude)


def run_case(spec: RunSpec, simulator: Simulator) -> dict:
    """Run one controller on the simulated arm; returns metrics, integrals and decimated traces."""
    rig = prepare_rig(spec)
    protocol = Protocol.load(rig.dbc_path(spec.dbc_path), rig.node_ids)
    settings = read_critic_settings(rig, "acd")
    observer = TraceObserver(ModelCompensation(nominal_modules(rig)), settings.q, settings.r,
                             rig.cycle_period, every=spec.trace_every)
    overrides = SimOverrides(friction_scale=spec.friction_scale, payload_scale=spec.payload_scale,
                             torque_noise_scale=spec.torque_noise_scale,
                             external_torque=spec.pulse.for_joints(len(rig.modules)) if spec.pulse else None,
                             substeps=spec.substeps)
    bus = f"virtual:experiment_{os.getpid()}_{time.monotonic_ns()}"
    holder: dict = {}
    if spec.frame_loss > 0:
        # mus_hil.fault_injection: on the virtual bus in lockstep, on the in-memory link in direct mode.
        bus += f"?drop={spec.frame_loss:g}&seed={spec.frame_loss_seed}"
    options = RunOptions(controller=spec.controller, mode=spec.mode, duration=spec.duration, bus=bus,
                         digest=False)
    started = time.monotonic()
    result = run_simulated(rig, protocol, options, simulator=simulator, observer=observer, overrides=overrides,
                           session_hook=lambda s: holder.setdefault("session", s))
    law = holder["session"].law
    out = {
        "case": spec.case, "controller": spec.controller, "mode": spec.mode, "duration_s": spec.duration,
        "completed": result.completed, "reason": result.reason, "exit_code": result.exit_code,
        **result.metrics.as_dict(),
        "integral_cost": observer.integral_cost,
        "weight_convergence_s": observer.weight_convergence_time(),
        "final_weights": getattr(law, "weights", None),
        "initial_weights": getattr(law, "initial_weights", None),
        "counters": dict(result.counters),
        "frames_dropped": _dropped(result.counters),
        "wall_time_s": time.monotonic() - started,
        "trace": {k: v.tolist() for k, v in observer.arrays().items()},
        "event_trigger": (trigger_summary(observer.triggers, observer.tracking_cycles,
                                          observer.tracking_cycles * rig.cycle_period, len(rig.modules))
                          if hasattr(law, "trigger") else None),
    }
    for key in ("final_weights", "initial_weights"):
        if isinstance(out[key], np.ndarray):
            out[key] = out[key].tolist()
    return out


def _dropped(counters: dict) -> int | None:
    """Frames the fault injection dropped, both directions (None when none was injected)."""
    found = [v for k, v in counters.items() if k.startswith("injected_") and k.endswith("_dropped")]
    return sum(found) if found else None


def resolve(path: Path | None) -> str | None:
    return None if path is None else str(path)
