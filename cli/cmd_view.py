"""`tcal view RUN.rrd`: open a rerun recording (e.g. from `tcal replay --rerun`) in the rerun viewer."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import click

from .common import emit, info, json_option


def _human(result: dict[str, Any]) -> str:
    verb = "opened" if result["spawned"] else "would open"
    lines = [f"{verb}: {', '.join(result.get('paths', [result['path']]))}", f"command: {' '.join(result['command'])}"]
    lines += [f"recording: {r['application_id']} / {r['recording_id']}" for r in result["recordings"]]
    lines.append(f"views: {', '.join(result['views']) or '(no blueprint)'}")
    lines.append(f"entities: {len(result['entities'])}")
    return "\n".join(lines)


@click.command("view")
@click.argument("rrd", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--dry-run", is_flag=True, help="Check the file and print the viewer command; start nothing.")
@click.option("--wait", is_flag=True, help="Block until the viewer window is closed (default: detach).")
@click.option("--web", is_flag=True, help="Serve the web viewer (prints a URL; runs until Ctrl-C). For headless hosts.")
@json_option
def view(rrd: tuple[Path, ...], dry_run: bool, wait: bool, web: bool, as_json: bool) -> int:
    """Open one or several .rrd recordings in the rerun viewer bundled with rerun-sdk.

    Each file is checked first (it must be a rerun .rrd holding a recording); their recordings,
    entities and blueprint views are listed. Several files open in one viewer, side by side in its
    recordings list (each replay run has its own recording id), for comparison. With --json one object
    with `path` (and `paths`), `recordings`, `entities`, `views`, `command`, `spawned`, `pid`,
    `returncode` goes to stdout.
    Exit 2 for a missing or non-.rrd file, or no display (use --web); 1 if the viewer fails.

    \b
    Example:
      tcal replay log.blf --rerun run.rrd
      tcal view run.rrd
      tcal view run.rrd --web
      tcal view high_mu.rrd low_mu.rrd
      tcal view run.rrd --dry-run --json
    """
    from tcal.replay.recording import open_viewer

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = open_viewer(list(rrd), dry_run=dry_run, wait=wait, web=web).to_dict()
    # rerun's reader warns in two lines (e.g. "RRD file has no footer/manifest …"); if the file then fails the
    # error says what is wrong in one line, if it reads the warning becomes a one-line note
    for w in caught:
        if type(w.message).__name__ == "RerunWarning":
            info(f"note: {' '.join(str(w.message).split())}")
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    emit(result, as_json, human=_human)
    rc = result["returncode"]
    if rc:
        info(f"tcal view: the rerun viewer exited with code {rc} (run with --wait to see its messages)")
        return 1
    return 0
