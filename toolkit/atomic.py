"""Atomic file output (write to a temp file in the same folder, then rename over the target) and strict JSON."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import TcalError


@contextmanager
def atomic_path(target: str | os.PathLike[str], suffix: str | None = None, *, immediate: bool = False
                ) -> Iterator[Path]:
    """Yield a temporary path next to `target`; on success it is renamed onto `target`.

    On any exception (also SIGTERM inside `tcal.toolkit.outputs.all_or_nothing`) the temporary file is removed
    and `target` is left untouched. Inside `all_or_nothing` the rename waits for the end of that block (all
    outputs of a command or none), unless `immediate` (caches). An OS error (permission, disk full, a folder
    gone) is a TcalError naming `target`.
    """
    from .outputs import active_transaction

    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise TcalError("output folder does not exist", path=folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or target.suffix or ".tmp", dir=folder)
    except OSError as exc:
        raise TcalError(f"cannot write: {exc.strerror or exc}", path=target) from None
    os.close(fd)
    tmp_path = Path(tmp)
    tx = None if immediate else active_transaction()
    try:
        yield tmp_path
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp creates 0600; give the file ordinary permissions
        if tx is not None:
            tx.stage(tmp_path, target)
        else:
            os.replace(tmp_path, target)
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        raise TcalError(f"cannot write: {exc.strerror or exc}", path=target) from None
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text_atomic(target: str | os.PathLike[str], text: str, *, immediate: bool = False) -> None:
    """Write text atomically (see `atomic_path`)."""
    with atomic_path(target, immediate=immediate) as tmp:
        tmp.write_text(text, encoding="utf-8")


def json_safe(obj: Any) -> Any:
    """Make an object JSON-safe: numpy scalars and arrays → Python numbers and lists, NaN/inf → None, paths → str."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if hasattr(obj, "tolist") and not isinstance(obj, str):
        return json_safe(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def to_json(obj: Any) -> str:
    """Strict JSON text (no NaN), indented."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False)


def subplots(*args: Any, **kw: Any) -> Any:
    """matplotlib's `pyplot.subplots` on the Agg backend (no display needed): (figure, axes)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kw)


def save_figure(fig: Any, path: str | os.PathLike[str], *, grid_and_legend: bool = False) -> None:
    """Lay out a matplotlib figure, write it atomically (format from the suffix, default PNG) and close it.

    `grid_and_legend`: a light grid and a legend on every axes first.
    """
    import matplotlib.pyplot as plt

    if grid_and_legend:
        for ax in fig.axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fmt = os.path.splitext(str(path))[1].lstrip(".").lower() or "png"
    with atomic_path(path, suffix=f".{fmt}") as tmp:
        fig.savefig(tmp, dpi=110, format=fmt)
    plt.close(fig)
