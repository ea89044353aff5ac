"""Helpers shared by the test files (importable as `helpers`: pyproject's pytest `pythonpath`)."""

from __future__ import annotations

from tcal.cli.main import main


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:  # noqa: ANN001
    """Run `tcal ARGV…` in this process: (exit code, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return int(code or 0), out, err
