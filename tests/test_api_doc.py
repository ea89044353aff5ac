"""docs/api.md's snippets run: the cheap ones whole on the sample logs, the simulator ones (replay, simulate,
validate: seconds each, covered by their own tests) for their imports and the names they call."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"^## (.+?)\n.*?```python\n(.*?)```", DOC, flags=re.S | re.M)
RUN_WHOLE = {"Decode a log", "Fit a tyre", "Estimate the pushing force"}


def test_the_page_has_the_five_tasks() -> None:
    titles = {t for t, _ in BLOCKS}
    assert {"Decode a log", "Fit a tyre", "Estimate the pushing force", "Replay a field log", "Simulate"} <= titles


@pytest.mark.parametrize(("title", "code"), BLOCKS, ids=[t for t, _ in BLOCKS])
def test_snippet_runs(title: str, code: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "sample_logs").symlink_to(ROOT / "sample_logs")
    monkeypatch.chdir(tmp_path)
    tree = ast.parse(code)
    if title not in RUN_WHOLE:
        imports = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
        ns: dict = {}
        exec(compile(ast.Module(imports, []), title, "exec"), ns)  # noqa: S102 - our own documentation
        called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert {c for c in called if c not in ns and c not in dir(__builtins__)} <= {"print", "len"}
        return
    exec(compile(tree, title, "exec"), {})  # noqa: S102
