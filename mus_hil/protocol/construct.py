"""Fast constructors for the typed protocol values (frozen, slotted dataclasses).

A frozen dataclass's __init__ sets each field through object.__setattr__, which makes building a
JointState cost ~1 µs, more than decoding its frame. The decoders run ~5 times per 1 ms cycle, so
they build the same instances by setting the slots directly: same class, same fields, still
frozen to everyone else. Only for slotted dataclasses without __post_init__ (else the class
itself is returned); tests compare every message type with its own constructor.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable


def fast_constructor(cls: type) -> Callable[..., object]:
    """A function taking the fields positionally and returning `cls(*fields)`, minus __init__."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__") or "__slots__" not in cls.__dict__:
        return cls
    fields = [f.name for f in dataclasses.fields(cls) if f.init]
    if len(fields) != len(dataclasses.fields(cls)):
        return cls
    env: dict[str, object] = {"_new": object.__new__, "_cls": cls}
    lines = [f"def build({', '.join(fields)}):", "    o = _new(_cls)"]
    for i, name in enumerate(fields):
        env[f"_set{i}"] = cls.__dict__[name].__set__      # the slot's member descriptor
        lines.append(f"    _set{i}(o, {name})")
    lines.append("    return o")
    namespace: dict[str, object] = {}
    exec(compile("\n".join(lines) + "\n", f"<constructor {cls.__name__}>", "exec"), env, namespace)
    return namespace["build"]  # type: ignore[return-value]
