"""Each room's `__init__` exports its entry points, lazily: importing the rooms loads no heavy dependency."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

ROOMS = ("tcal.toolkit", "tcal.toolkit.io", "tcal.estimators", "tcal.fit", "tcal.replay")
HEAVY = ("numpy", "scipy", "pandas", "numba", "rerun", "matplotlib", "asammdf", "filterpy", "cantools", "pint")


@pytest.mark.parametrize("room", ROOMS)
def test_every_exported_name_resolves(room: str) -> None:
    pkg = importlib.import_module(room)
    assert pkg.__all__, room
    missing = [n for n in pkg.__all__ if getattr(pkg, n, None) is None]
    assert missing == []
    assert set(pkg.__all__) <= set(dir(pkg))
    with pytest.raises(AttributeError):
        pkg.no_such_name  # noqa: B018


def test_importing_the_rooms_and_the_cli_loads_nothing_heavy() -> None:
    code = ("import sys, " + ", ".join(ROOMS) + ", tcal.cli.main\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""
