"""Helpers for the recording tests."""

from __future__ import annotations

from types import SimpleNamespace

from mus_hil.cli import main


def mus_hil(capsys, *args: str) -> SimpleNamespace:
    """Run `mus-hil ARGS` in this process (no interpreter start-up): returncode, stdout, stderr."""
    capsys.readouterr()
    code = main(list(args))
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=out, stderr=err)
