"""Helpers for the recording tests."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

from mus_hil.cli import main
from mus_hil.rig import default_rig_path


def mus_hil(capsys, *args: str) -> SimpleNamespace:
    """Run `mus-hil ARGS` in this process (no interpreter start-up): returncode, stdout, stderr."""
    capsys.readouterr()
    code = main(list(args))
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=out, stderr=err)


def short_rig(directory: Path) -> Path:
    """The packaged rig with a 0.3 s approach instead of 1.5 s: demo logs of a quarter the size."""
    rig = default_rig_path()
    text = rig.read_text()
    shortened = re.sub(r"(?m)^approach_s = [0-9.]+", "approach_s = 0.3", text)
    assert shortened != text
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "short.toml").write_text(shortened)
    for urdf in rig.parent.glob("*.urdf"):
        (directory / urdf.name).write_bytes(urdf.read_bytes())
    return directory / "short.toml"
