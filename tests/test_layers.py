"""The house's rules, checked on the source (ARCHITECTURE.md): imports only run downward, and no module
imports another module's private (`_name`) objects.

Rooms, top to bottom: cli → replay → {fit, estimators} → toolkit. fit and estimators are side by side and do
not import each other; toolkit imports nothing above it. Inside a package, its own private modules
(`toolkit/io/_blf.py`, `toolkit/_kernel.py`) are its business; a private name is one that starts with `_`
and is not a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("cli", "replay", "fit", "estimators", "toolkit")
#: room → the rooms it may import (besides itself)
ALLOWED = {"cli": {"replay", "fit", "estimators", "toolkit"}, "replay": {"fit", "estimators", "toolkit"},
           "fit": {"toolkit"}, "estimators": {"toolkit"}, "toolkit": set()}


def _module_of(path: Path) -> list[str]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _absolute(node: ast.ImportFrom, module: list[str], is_package: bool) -> list[str]:
    """`from ..x import y` in tcal.<module> → ['room', ..., 'x'] (without the `tcal` prefix)."""
    if node.level == 0:
        name = (node.module or "").split(".")
        return name[1:] if name[0] == "tcal" else []
    base = module if is_package else module[:-1]
    base = base[: len(base) - (node.level - 1)]
    return base + (node.module.split(".") if node.module else [])


def _is_module(target: list[str], name: str) -> bool:
    d = ROOT.joinpath(*target)
    return (d / f"{name}.py").is_file() or (d / name / "__init__.py").is_file()


def violations(source: str, module: list[str], is_package: bool = False) -> list[str]:
    """Rule breaks of one module's source; `module` is its dotted path below tcal, e.g. ['fit', 'validate']."""
    room = module[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        targets: list[tuple[list[str], list[str]]] = []
        if isinstance(node, ast.Import):
            targets = [(a.name.split(".")[1:], []) for a in node.names if a.name.split(".")[0] == "tcal"]
        elif isinstance(node, ast.ImportFrom):
            targets = [(_absolute(node, module, is_package), [a.name for a in node.names])]
        for target, names in targets:
            if not target or target[0] not in ROOMS:
                continue
            if target[0] != room and target[0] not in ALLOWED[room]:
                out.append(f"{'.'.join(module)} imports {'.'.join(target)} (a room above or beside it)")
            for n in names:
                if n.startswith("_") and not n.startswith("__") and not _is_module(target, n):
                    out.append(f"{'.'.join(module)} imports the private {n} of {'.'.join(target)}")
    return out


def _sources() -> list[Path]:
    return sorted(p for room in ROOMS for p in (ROOT / room).rglob("*.py"))


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_module_follows_the_house_rules(path: Path) -> None:
    assert violations(path.read_text(encoding="utf-8"), _module_of(path), path.name == "__init__.py") == []


@pytest.mark.parametrize(("source", "module", "needle"), [
    ("from tcal.replay.pipeline import replay_log", ["toolkit", "simulate"], "imports replay.pipeline"),
    ("from ...replay import pipeline", ["toolkit", "io", "decode"], "imports replay"),
    ("import tcal.cli.main", ["fit", "tir"], "imports cli.main"),
    ("from tcal.estimators.force import estimate_force", ["fit", "validate"], "beside"),
    ("from tcal.fit.magic_formula import fit_mu", ["estimators", "force"], "beside"),
    ("from .decode import _read", ["toolkit", "io", "writer"], "private _read of toolkit.io.decode"),
    ("from tcal.toolkit.units import _parse", ["toolkit", "io", "mapping"], "private _parse"),
])
def test_a_planted_violation_is_caught(source: str, module: list[str], needle: str) -> None:
    found = violations(source, module)
    assert len(found) == 1 and needle in found[0], found


def test_allowed_imports_pass() -> None:
    ok = ("from tcal.toolkit.io.decode import decode_log\nfrom .identify import find_push\n"
          "from tcal.fit.magic_formula import fit_mu\nfrom tcal.toolkit.io import _blf\n")
    assert violations(ok, ["replay", "pipeline"]) == []
