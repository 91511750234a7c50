"""Reading the user's input files, with one clear error for a missing or unreadable one."""

from __future__ import annotations

from pathlib import Path

from mus_hil.errors import MusHilError


def read_text(path: Path, what: str, error: type[MusHilError]) -> str:
    """The file's UTF-8 text; `error("<what> not found: PATH")` and the like otherwise."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {what} {path}: {exc}") from None
