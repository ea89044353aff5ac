"""The output guard: what a command writes is checked before any work starts, and written all or nothing.

- `check_outputs(outputs, inputs)` refuses, with one TcalError naming the path: an output that is an input
  (same inode, also through a symlink or hard link), a suffix that does not fit what is written, a folder
  that is missing or not writable, an output that is a folder, two outputs on one path.
- `all_or_nothing()` makes every `tcal.toolkit.atomic` write inside it go to a temporary file next to its
  target; the renames onto the targets happen only when the block ends without an exception, so a failed
  run leaves nothing new and nothing changed. Inside it SIGTERM raises `Terminated` (a SystemExit, code 143)
  so that the temporary files are removed on the way out. The renames themselves are all or nothing too (a
  target replaced before a later rename failed is put back). `commit_pending()` does them early: a command calls
  it before it reports what it wrote.

- `check_output_folder(folder, what, inputs)` does the same for a folder a command fills (synth --fleet).

`tcal.cli.main` wraps every command in `all_or_nothing()` (but `batch`, which keeps each finished log and
guards each log's outputs on their own: `replay.batch._guarded`); each command calls `check_outputs` first.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path

from .errors import TcalError

PathLike = str | os.PathLike[str]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path: PathLike, suffixes: Sequence[str], what: str = "output",
                 inputs: Iterable[PathLike | None] = ()) -> Path:
    """One output (see `check_outputs`); returns it as a Path."""
    return check_outputs([(path, suffixes, what)], inputs)[0]


def check_outputs(outputs: Iterable[tuple[PathLike | None, Sequence[str], str]],
                  inputs: Iterable[PathLike | None] = ()) -> list[Path]:
    """Check every (path, allowed suffixes, what it is) output against the command's input files.

    None outputs are skipped. Returns the checked paths in order. Raises TcalError (exit 2) naming the path.
    """
    ins = [Path(p) for p in inputs if p is not None and str(p) != ""]
    ins = [p for p in ins if p.exists()]
    seen: dict[str, Path] = {}
    out: list[Path] = []
    for raw, suffixes, what in outputs:
        if raw is None:
            continue
        path = Path(raw)
        name = path.name.lower()
        if suffixes and not any(name.endswith(s.lower()) for s in suffixes):
            got = path.suffix or "no suffix"
            raise TcalError(f"{what} must end in {' or '.join(suffixes)} (got {got})", path=path)
        for inp in ins:
            if _same_file(path, inp):
                raise TcalError(f"{what} would overwrite the input {inp}: choose another name", path=path)
        if path.is_dir():
            raise TcalError(f"{what} is a folder", path=path)
        folder = path.parent if str(path.parent) else Path(".")
        if not folder.is_dir():
            raise TcalError(f"output folder does not exist (for the {what})", path=folder)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise TcalError(f"output folder is not writable (for the {what})", path=folder)
        if path.exists() and not os.access(path, os.W_OK):
            raise TcalError(f"{what} exists and is read-only", path=path)
        key = os.path.normcase(os.path.abspath(path))
        if key in seen:
            raise TcalError(f"two outputs on the same path ({what})", path=path)
        seen[key] = path
        out.append(path)
    return out


def check_output_folder(folder: PathLike, what: str, inputs: Iterable[PathLike | None] = ()) -> Path:
    """Check a folder a command writes into (created if missing): not a file, its nearest existing ancestor
    writable, and no input file inside it (it could be overwritten). Raises TcalError naming the path."""
    root = Path(folder)
    if root.exists() and not root.is_dir():
        raise TcalError(f"{what} is a file, not a folder", path=root)
    existing = root
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not os.access(existing if str(existing) else Path("."), os.W_OK | os.X_OK):
        raise TcalError(f"folder is not writable (for the {what})", path=existing)
    top = root.resolve()
    for raw in inputs:
        if raw is None or str(raw) == "" or not Path(raw).exists():
            continue
        if top in Path(raw).resolve().parents:
            raise TcalError(f"the input {raw} lies inside the {what}, which this command writes into: move it out",
                            path=root)
    return root


# --------------------------------------------------------------------------------- all-or-nothing writes


class Terminated(SystemExit):
    """SIGTERM inside `all_or_nothing` (exit status 143 = 128 + 15)."""

    def __init__(self) -> None:
        super().__init__(143)


@dataclass
class Transaction:
    """Temporary files waiting to be renamed onto their targets."""

    staged: list[tuple[Path, Path]] = field(default_factory=list)

    def stage(self, tmp: Path, target: Path) -> None:
        self.staged = [(t, g) for t, g in self.staged if g != target or _drop(t)]  # a second write wins
        self.staged.append((tmp, target))

    def commit(self) -> None:
        """Rename every staged file onto its target (in the order written), all or nothing: an existing target
        is first moved aside, and if a later rename fails every target done so far is put back as it was."""
        done: list[tuple[Path, Path | None]] = []  # (target, its previous content moved aside, or None)
        try:
            for tmp, target in self.staged:
                try:
                    backup = None
                    if target.is_file() or target.is_symlink():
                        backup = target.with_name(f"{tmp.name}.old")
                        os.replace(target, backup)
                    try:
                        os.replace(tmp, target)
                    except OSError:
                        if backup is not None:
                            os.replace(backup, target)
                        raise
                except OSError as exc:
                    raise TcalError(f"cannot write: {exc.strerror or exc}", path=target) from None
                done.append((target, backup))
        except BaseException:
            for target, backup in reversed(done):
                try:
                    if backup is not None:
                        os.replace(backup, target)
                    else:
                        target.unlink(missing_ok=True)
                except OSError:
                    pass
            self.rollback()
            raise
        for _, backup in done:
            if backup is not None:
                _drop(backup)
        self.staged = []

    def rollback(self) -> None:
        """Remove every staged temporary file; the targets stay as they were."""
        for tmp, _ in self.staged:
            _drop(tmp)
        self.staged = []


def _drop(tmp: Path) -> bool:
    try:
        tmp.unlink(missing_ok=True)
    except OSError:
        pass
    return False


_ACTIVE: ContextVar[Transaction | None] = ContextVar("tcal_output_transaction", default=None)


def active_transaction() -> Transaction | None:
    """The innermost `all_or_nothing` transaction, if any (used by tcal.toolkit.atomic)."""
    return _ACTIVE.get()


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise Terminated()


@contextmanager
def all_or_nothing() -> Iterator[Transaction]:
    """Defer every atomic write inside the block to its end; commit on success, remove on any exception."""
    tx = Transaction()
    token = _ACTIVE.set(tx)
    old = None
    try:
        old = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: no handler (the temp files are still removed on exceptions)
        old = None
    try:
        yield tx
        tx.commit()
    except BaseException:
        tx.rollback()
        raise
    finally:
        _ACTIVE.reset(token)
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def commit_pending() -> None:
    """Write now what the running command has staged (all or nothing, as at the end of `all_or_nothing`).

    A command calls it before it reports `wrote …` and prints its result, so that a failing rename is its one
    error (exit 2) instead of following a success report (and, under --json, a second JSON object)."""
    tx = active_transaction()
    if tx is not None:
        tx.commit()


@contextmanager
def immediate_writes() -> Iterator[None]:
    """Inside the block atomic writes are renamed at once (scratch files a function reads back itself)."""
    token = _ACTIVE.set(None)
    try:
        yield
    finally:
        _ACTIVE.reset(token)
