"""The recorder interface that stages receive (never import a backend): a side channel for logs.

Stages call these methods; backends (``record_rerun.RerunRecorder``, ``record_mcap.McapRecorder``)
write files, ``MemoryRecorder`` keeps everything for tests, ``NullRecorder`` drops it.
Entity paths are ``<stage>/<quantity>`` (``inverse/multipliers``, ``pressure/chamber_0``).
Timelines: simulation time in seconds (``time_s``) and a photo index (``frame``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class Recorder(Protocol):
    def series(self, path: str, times_s: NDArray, values: NDArray, names: Sequence[str] | None = None) -> None:
        """Bulk time series: times (n_t,), values (n_t,) or (n_t, n_channels) with optional channel names."""

    def points(self, path: str, points: NDArray, *, time_s: float | None = None, frame: int | None = None) -> None:
        """2D points (n, 2) in m (or pixels under an ``image`` path)."""

    def lines(
        self, path: str, strips: Sequence[NDArray], *, time_s: float | None = None, frame: int | None = None
    ) -> None:
        """Polylines, each (n_i, 2)."""

    def image(self, path: str, image: NDArray, *, frame: int | None = None) -> None:
        """An image (H, W) or (H, W, 3) uint8 in BGR order (OpenCV's)."""

    def values(
        self, path: str, data: Mapping[str, Any], *, time_s: float | None = None, frame: int | None = None
    ) -> None:
        """A small JSON-able record (settings, residuals, a summary)."""

    def text(self, path: str, message: str, level: str = "info") -> None:
        """A human-readable log line."""

    def stage(self, name: str) -> Any:
        """Context manager around one pipeline stage (start, end, wall time)."""

    def close(self) -> None:
        """Flush and close; safe to call twice."""


class _StageTimer:
    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        self._stage_event(name, "start", 0.0)
        ok = False
        try:
            yield
            ok = True
        finally:
            self._stage_event(name, "end" if ok else "failed", time.perf_counter() - start)

    def _stage_event(self, name: str, event: str, seconds: float) -> None:
        pass


class NullRecorder(_StageTimer):
    """Drops everything (``--no-log``)."""

    def series(self, path, times_s, values, names=None): ...
    def points(self, path, points, *, time_s=None, frame=None): ...
    def lines(self, path, strips, *, time_s=None, frame=None): ...
    def image(self, path, image, *, frame=None): ...
    def values(self, path, data, *, time_s=None, frame=None): ...
    def text(self, path, message, level="info"): ...
    def close(self): ...


@dataclass
class Record:
    kind: str
    path: str
    data: Any
    time_s: float | None = None
    frame: int | None = None
    extra: dict = field(default_factory=dict)


class MemoryRecorder(_StageTimer):
    """Keeps every call in ``records`` (for tests and for comparing with the file backends)."""

    def __init__(self) -> None:
        self.records: list[Record] = []
        self.closed = False

    def series(self, path, times_s, values, names=None):
        self.records.append(Record("series", path, np.array(values), extra={"times_s": np.array(times_s), "names": names}))

    def points(self, path, points, *, time_s=None, frame=None):
        self.records.append(Record("points", path, np.array(points), time_s, frame))

    def lines(self, path, strips, *, time_s=None, frame=None):
        self.records.append(Record("lines", path, [np.array(s) for s in strips], time_s, frame))

    def image(self, path, image, *, frame=None):
        self.records.append(Record("image", path, np.array(image), None, frame))

    def values(self, path, data, *, time_s=None, frame=None):
        self.records.append(Record("values", path, dict(data), time_s, frame))

    def text(self, path, message, level="info"):
        self.records.append(Record("text", path, message, extra={"level": level}))

    def _stage_event(self, name, event, seconds):
        self.records.append(Record("stage", name, event, extra={"seconds": seconds}))

    def close(self):
        self.closed = True

    def paths(self, kind: str | None = None) -> list[str]:
        return [r.path for r in self.records if kind is None or r.kind == kind]

    def get(self, path: str) -> list[Record]:
        return [r for r in self.records if r.path == path]


NULL_RECORDER = NullRecorder()
