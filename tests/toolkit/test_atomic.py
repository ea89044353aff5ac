"""Atomic output: a failed write leaves the old file and no temp file; permissions follow the umask."""

import os

import pytest

from tcal.toolkit.atomic import atomic_path, write_text_atomic
from tcal.toolkit.errors import TcalError


def test_crash_keeps_previous_file(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half-writ")
        raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_permissions_follow_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


def test_missing_folder(tmp_path):
    with pytest.raises(TcalError, match="output folder does not exist"):
        write_text_atomic(tmp_path / "nope" / "a.txt", "x")
