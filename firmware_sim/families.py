"""Simulated drive families, chosen like the controller's by the rig's `[drive] family`.

Each family registers a factory for its emulated arm (its firmware's frames and state on top of
the shared `ArmPlant`); the simulator's `arm()` and `firmware-sim --rig` build the rig's arm here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol as Interface

from firmware_sim.compiled_stage import prefer_compiled
from mus_hil.errors import ConfigError
from mus_hil.protocol import Frame, Protocol
from mus_hil.rig import RigConfig
from mus_hil.simulation import SimOverrides


class EmulatedArm(Interface):
    """What the runner, the direct link and `firmware-sim` need from a family's emulated arm."""

    mode: str                       # lockstep | realtime
    cycles: int
    sim_time: float
    on_emcy: Callable[..., None] | None      # a fault the modules report (printed by firmware-sim)
    on_foreign: Callable[[Frame], None] | None   # another sender on a module's own id
    # Optional (default False): right after the arm answered a frame, the runner lets the answer's
    # receiver run before the arm's tick (at most one tick interval later), so the answer's latency
    # holds no housekeeping.
    tick_waits_for_answer: bool

    def boot(self, now: float) -> list[Frame]: ...
    def handle(self, frame: Frame, now: float) -> list[Frame]: ...
    def tick(self, now: float) -> list[Frame]: ...
    def excuse_stall(self, seconds: float) -> None: ...
    def link_counters(self) -> dict[str, int]: ...
    def fault_summary(self) -> str: ...


ArmFactory = Callable[[RigConfig, Protocol, str, SimOverrides], EmulatedArm]
_FAMILIES: dict[str, ArmFactory] = {}


def register_arm(family: str, factory: ArmFactory) -> None:
    _FAMILIES[family] = factory


def make_arm(rig: RigConfig, protocol: Protocol, mode: str = "lockstep",
             overrides: SimOverrides | None = None) -> EmulatedArm:
    """The rig's emulated arm in `mode`; ConfigError for a family nobody simulates."""
    factory = _FAMILIES.get(rig.drive_family)
    if factory is None:
        raise ConfigError(f"no simulated modules for drive family {rig.drive_family!r}; "
                          f"simulated: {', '.join(sorted(_FAMILIES))}")
    overrides = overrides or SimOverrides()
    delay = overrides.command_delay_s
    if delay:
        if rig.drive_family != "mus_joint" or mode != "lockstep":
            raise ConfigError("a command delay is simulated in lockstep on the mus_joint modules only "
                              f"(here: {rig.drive_family}, {mode}); a realtime run has its own latency")
        if not 0.0 < delay < rig.cycle_period:
            raise ConfigError(f"command delay {delay:g} s: must be between 0 and the cycle period "
                              f"({rig.cycle_period:g} s)")
    if mode == "realtime":
        prefer_compiled()           # the plant answers the wall clock: compiled, before the run starts
    return factory(rig, protocol, mode, overrides)


def _mus_joint(rig: RigConfig, protocol: Protocol, mode: str, overrides: SimOverrides) -> EmulatedArm:
    from firmware_sim.arm import ArmSimulator
    return ArmSimulator(rig, protocol, mode=mode, overrides=overrides)


def _odrive(rig: RigConfig, protocol: Protocol, mode: str, overrides: SimOverrides) -> EmulatedArm:
    from firmware_sim.odrive.arm import OdriveArm
    return OdriveArm(rig, mode, overrides)


def _cia402(rig: RigConfig, protocol: Protocol, mode: str, overrides: SimOverrides) -> EmulatedArm:
    from firmware_sim.cia402.arm import Cia402Arm
    return Cia402Arm(rig, mode=mode, overrides=overrides)


register_arm("mus_joint", _mus_joint)


def _mit(rig: RigConfig, protocol: Protocol, mode: str, overrides: SimOverrides) -> EmulatedArm:
    from firmware_sim.mit import MitArm
    return MitArm(rig, mode=mode, overrides=overrides)


register_arm("mit", _mit)
register_arm("odrive", _odrive)
register_arm("cia402", _cia402)
