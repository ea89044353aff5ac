"""The `Frames` type: a CAN log as flat numpy arrays (one row per data frame)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Frames:
    """Data frames of a CAN log, column-wise.

    time: float64 (n,), s — timestamps as the log gives them after tcal's corrections (absolute epoch
        seconds where the format records a start time, else relative to the log start).
    channel: int16 (n,), 0-based bus channel (TRC's 1-based numbers are shifted).
    arbitration_id: uint32 (n,), the 11- or 29-bit identifier without flag bits.
    is_extended: bool (n,), 29-bit identifier.
    dlc: uint8 (n,), number of valid data bytes (CAN FD DLC codes already converted to lengths).
    data: uint8 (n, width), payload rows zero-padded to `width` (8 for classic CAN, 64 if any FD frame).
    is_fd: bool (n,).
    n_error, n_remote: error and remote frames seen (counted, not stored).
    start_time: epoch seconds of the log start if the format records one, else None.
    source: file path the frames came from.
    """

    time: np.ndarray
    channel: np.ndarray
    arbitration_id: np.ndarray
    is_extended: np.ndarray
    dlc: np.ndarray
    data: np.ndarray
    is_fd: np.ndarray
    n_error: int = 0
    n_remote: int = 0
    start_time: float | None = None
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @classmethod
    def allocate(cls, n: int, width: int = 8, **meta: object) -> Frames:
        """`n` rows to fill in place (payload zeroed); `meta`: counts, start_time, source, notes."""
        return cls(np.empty(n), np.empty(n, np.int16), np.empty(n, np.uint32), np.empty(n, bool),
                   np.empty(n, np.uint8), np.zeros((n, width), np.uint8), np.empty(n, bool), **meta)

    @classmethod
    def empty(cls, width: int = 8, source: str = "") -> Frames:
        """A log with no frames."""
        return cls.allocate(0, width, source=source)

    def select(self, mask: np.ndarray) -> Frames:
        """Rows where `mask` is true (counts and metadata kept)."""
        return Frames(self.time[mask], self.channel[mask], self.arbitration_id[mask], self.is_extended[mask],
                      self.dlc[mask], self.data[mask], self.is_fd[mask], self.n_error, self.n_remote,
                      self.start_time, self.source, list(self.notes))
