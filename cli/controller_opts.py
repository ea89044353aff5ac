"""`--controller FILE` and `--feedback ideal|estimated`, shared by simulate, replay and validate."""

from __future__ import annotations

from typing import Any

import click

from .common import file_option

controller_option = file_option(
    "--controller", "controller", "Controller TOML ([controller] with pid/es/feedback tables, as `tcal tune-es` "
    "writes it); default: the built-in PID and ES.")


def feedback_option(default: str | None, what: str) -> Any:
    """--feedback: the signal the ES maximises (ideal ΣF_x, or the force estimate with lag, bias and noise)."""
    return click.option(
        "--feedback", type=click.Choice(["ideal", "estimated"]), default=default,
        help=f"What the ES sees as J: the simulator's ΣF_x (ideal) or a pushing-force estimate with the force "
             f"estimator's lag, slow bias and noise (estimated). {what}")
