"""rerun backend of the recorder (the only module that imports ``rerun``).

Writes an .rrd file through an explicit ``rr.RecordingStream`` (no global state) with a default
blueprint stored in the file: the body's 2D shape, the photo with its overlay, time series of the
pressures and of the forces, and the text log. Timelines: ``time_s`` (a duration, simulation
seconds) and ``frame`` (a sequence, the photo index). Series go in bulk through ``send_columns``.
"""

from __future__ import annotations

import uuid
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .record import _StageTimer

_LEVELS = {
    "debug": rr.TextLogLevel.DEBUG,
    "info": rr.TextLogLevel.INFO,
    "warn": rr.TextLogLevel.WARN,
    "warning": rr.TextLogLevel.WARN,
    "error": rr.TextLogLevel.ERROR,
    "critical": rr.TextLogLevel.CRITICAL,
    "fatal": rr.TextLogLevel.CRITICAL,
}


def default_blueprint() -> rrb.Blueprint:
    """Shape and photo on the left; pressures, forces, constraints and the log on the right.

    The photo view shows ``extract/photo`` and anything logged under it (overlays in pixels,
    e.g. ``extract/photo/outline``); the shape view shows every other 2D entity (in m).
    """
    shape = rrb.Spatial2DView(origin="/", name="Shape (m)", contents=["+ /**", "- /extract/photo/**"])
    photo = rrb.Spatial2DView(origin="/extract/photo", name="Photo")
    pressures = rrb.TimeSeriesView(origin="/pressure", name="Pressures (Pa)")
    forces = rrb.TimeSeriesView(
        origin="/inverse",
        name="Forces and multipliers",
        contents=["+ /inverse/multipliers/**", "+ /inverse/support_reactions/**", "+ /inverse/actuation/**"],
    )
    constraints = rrb.TimeSeriesView(origin="/trajectory", name="Constraints")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(shape, photo),
            rrb.Vertical(pressures, forces, rrb.Tabs(constraints, rrb.TextLogView(origin="/", name="Log"))),
        ),
        collapse_panels=True,
    )


class RerunRecorder(_StageTimer):
    """Writes every recorder call into an .rrd file.

    Parameters
    ----------
    path : the .rrd file (created or overwritten; its folder must exist).
    recording_id : shared with the MCAP log so the two can be matched (random if None).
    blueprint : the default blueprint stored in the file (``default_blueprint()`` if None).
    """

    def __init__(
        self, path: str | Path, *, recording_id: str | None = None, blueprint: rrb.Blueprint | None = None
    ) -> None:
        self.path = Path(path)
        self.recording_id = recording_id or uuid.uuid4().hex
        self._rec = rr.RecordingStream("msc", recording_id=self.recording_id)
        self._rec.save(str(self.path), default_blueprint=blueprint or default_blueprint())
        self._rec.set_log_tick_enabled(False)  # keep the wall-clock log_time, drop the tick counter
        self.closed = False

    def _at(self, time_s: float | None, frame: int | None) -> bool:
        """Set the timelines for one row; True if the row has any time (else it is logged static)."""
        self._rec.reset_time()  # set_time sticks to the thread: clear the previous row's times
        if time_s is not None:
            self._rec.set_time("time_s", duration=float(time_s))
        if frame is not None:
            self._rec.set_time("frame", sequence=int(frame))
        return time_s is not None or frame is not None

    def series(self, path, times_s, values, names=None):
        t = np.asarray(times_s, dtype=float).reshape(-1)
        v = np.asarray(values, dtype=float)
        if v.shape[0] != t.shape[0] or v.ndim not in (1, 2):
            raise ValueError(f"series {path}: values {v.shape} do not match times {t.shape}")
        ns = np.round(t * 1e9).astype("int64").astype("timedelta64[ns]")
        self._rec.send_columns(
            path, indexes=[rr.TimeColumn("time_s", duration=ns)], columns=rr.Scalars.columns(scalars=v)
        )
        if names is not None:
            self._rec.log(path, rr.SeriesLines(names=[str(n) for n in names]), static=True)

    def points(self, path, points, *, time_s=None, frame=None):
        timed = self._at(time_s, frame)
        self._rec.log(path, rr.Points2D(np.asarray(points, dtype=float).reshape(-1, 2), radii=-2.0), static=not timed)

    def lines(self, path, strips, *, time_s=None, frame=None):
        timed = self._at(time_s, frame)
        arrays = [np.asarray(s, dtype=float).reshape(-1, 2) for s in strips]
        self._rec.log(path, rr.LineStrips2D(arrays, radii=-1.5), static=not timed)

    def image(self, path, image, *, frame=None):
        timed = self._at(None, frame)
        img = np.asarray(image)
        if img.dtype == bool:
            img = img.astype(np.uint8) * 255
        archetype = rr.Image(img, color_model="BGR") if img.ndim == 3 else rr.Image(img, color_model="L")
        self._rec.log(path, archetype, static=not timed)

    def values(self, path, data, *, time_s=None, frame=None):
        timed = self._at(time_s, frame)
        fields = {}
        for key, val in data.items():
            arr = np.asarray(val)
            if arr.dtype.kind in "biuf" and arr.ndim <= 1:
                fields[str(key)] = arr.astype(float).reshape(-1)
            else:
                fields[str(key)] = str(val)
        if fields:
            self._rec.log(path, rr.AnyValues(**fields), static=not timed)

    def text(self, path, message, level="info"):
        self._rec.reset_time()
        self._rec.log(path, rr.TextLog(str(message), level=_LEVELS.get(str(level).lower(), rr.TextLogLevel.INFO)))

    def _stage_event(self, name, event, seconds):
        self._rec.reset_time()
        level = rr.TextLogLevel.ERROR if event == "failed" else rr.TextLogLevel.INFO
        suffix = "" if event == "start" else f" ({seconds:.3f} s)"
        self._rec.log("stages", rr.TextLog(f"stage {name}: {event}{suffix}", level=level))
        self._rec.log(f"stages/{name}", rr.AnyValues(event=event, wall_s=float(seconds)))
        self._rec.flush()

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A static markdown document ``metadata/<name>``; long or multi-line values become code blocks."""
        lines = [f"# {name}", ""]
        for key, val in data.items():
            val = str(val)
            if "\n" in val or len(val) > 120:
                lines += [f"**{key}**", "", "```", val.rstrip("\n"), "```", ""]
            else:
                lines.append(f"- **{key}**: `{val}`")
        self._rec.log(
            f"metadata/{name}", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True
        )

    def flush(self) -> None:
        if not self.closed:
            self._rec.flush()

    def close(self) -> None:
        """Flush and close the file (writes its footer); safe to call twice."""
        if self.closed:
            return
        self.closed = True
        self._rec.disconnect()
