"""The plant's two-joint step (both implicit stages) compiled to machine code by numba (the `fast`
extra), where that pays; the Python functions otherwise.

numba compiles :func:`firmware_sim.friction_stage.sdirk_stages_2` and the stage solver it calls from
their own source: the same floating-point operations in the same order, none fused (no fastmath), and
the same libm calls, so the results are the Python functions' bit for bit (tests/test_compiled_stage.py)
and so is every run's digest. Importing numba and loading the cached machine code costs ~1 s per
process, which a single run of a minute does not win back. So the compiled step is used where it pays:
in campaign workers (`prefer_compiled`), in realtime runs (the plant is on the wall clock's critical
path there; compiled before the run starts), and wherever MUS_HIL_COMPILED=1. MUS_HIL_COMPILED=0
keeps Python everywhere (e.g. an emulated CPU, where compiling takes a minute). The machine code is
compiled once per machine and cached on disk (numba's cache: `__pycache__` beside the source, or
NUMBA_CACHE_DIR).
"""

from __future__ import annotations

import os
import sys
import types
from collections.abc import Callable

from firmware_sim.friction_stage import sdirk_stages_2
from mus_hil.simulation import COMPILE_SWITCH as SWITCH

_state: dict[str, object] = {"preferred": False, "stages": None}


def prefer_compiled() -> None:
    """This process runs many cycles: plants built from now on use the compiled step when they can."""
    _state["preferred"] = True


def two_joint_stages() -> Callable:
    """The two-joint step for a plant built now: compiled when numba is there, SWITCH is not "0", and
    either SWITCH is "1" or this process prefers it; else sdirk_stages_2."""
    switch = os.environ.get(SWITCH, "").strip()
    if switch == "0" or not (switch == "1" or _state["preferred"]):
        return sdirk_stages_2
    if _state["stages"] is None:
        _state["stages"] = _compile()
    return _state["stages"]  # type: ignore[return-value]


def _compile() -> Callable:
    try:
        import numba
    except ModuleNotFoundError:
        return sdirk_stages_2
    try:
        return _compiled_with(numba)
    except Exception as exc:        # a broken numba/llvmlite install: Python gives the same numbers
        print(f"firmware-sim: note: the compiled plant step is unavailable ({type(exc).__name__}: "
              f"{str(exc).splitlines()[0] if str(exc) else ''}); using Python", file=sys.stderr)
        return sdirk_stages_2


def _compiled_with(numba) -> Callable:
    solver = numba.njit(cache=True)(sdirk_stages_2.__globals__["solve_stage_2"])
    # The same code, calling the compiled solver (nopython code calls only compiled functions).
    step = types.FunctionType(sdirk_stages_2.__code__, {**sdirk_stages_2.__globals__, "solve_stage_2": solver},
                              sdirk_stages_2.__name__)
    compiled = numba.njit(cache=True)(step)
    # Compile (or load the cached code) now, not in a plant's first step: a realtime run must not stall.
    friction = (0.0,) * 6
    compiled(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-4, 1e-4, 1.0, 1.0, friction, friction, 1e3)
    return compiled


def is_compiled(stages: Callable) -> bool:
    return stages is not sdirk_stages_2
