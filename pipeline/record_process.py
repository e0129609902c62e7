"""The run's logs written by a second process (``open_recorders(..., in_child=True)``).

Encoding the logs is most of what a command does besides its stages: in ``msc reconstruct`` of the
demo's 12 photos, importing rerun (0.2 s), the photos' PNGs for MCAP (0.15 s) and the rest of the
records took 0.5 s of 1.4 s; in ``msc control``, 0.6 s. None of it is needed by the stages, so
``ChildRecorder`` sends every recorder call, pickled, to ``python -m msc.pipeline.record_process``,
which opens the same backends (``record_files.open_backends``: the .rrd and the .mcap) and makes the
same calls on the other core.

What stays the same as in one process: the records and their order, the stage seconds (timed here,
in the parent: one ``_stage_event`` for both logs), the files (written by the same backends), and
the errors: an error of a backend (a full disk) is raised by ``close()``, with its file name. What
differs: such an error ends the run at ``close()`` and not at the call that met it (the child stops
logging at the first error). ``discard()`` (a run stopped by a signal) drops the calls the child has
not made yet, closes the MCAP and drops the .rrd, as in one process; a parent that dies without a
word (SIGKILL) closes the child's stdin, which the child takes as a discard.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from .atomic import remove_temporaries
from .child import Child, ChildGone, Jobs, picklable_error
from .record import _StageTimer


class ChildRecorder(_StageTimer):
    """A recorder whose backends live in a child process; see the module docstring.

    open_kwargs: the arguments of ``record_files.open_backends`` (paths, names, the provenance records).
    Raises ChildGone when no process can be started (the caller opens the backends itself).
    """

    def __init__(self, open_kwargs: dict[str, Any]) -> None:
        self.provenance = open_kwargs.get("info")
        self._rrd_path = Path(open_kwargs["out_dir"]) / f"{open_kwargs['name']}.rrd"  # written atomically at the end
        self._child = Child("msc.pipeline.record_process")
        self._lost: str | None = None
        self._call("open", open_kwargs)

    def _call(self, *job) -> None:
        if self._lost is not None:
            return
        try:
            self._child.send(job)
        except ChildGone as exc:
            self._lost = str(exc)

    def series(self, path, times_s, values, names=None):
        self._call("call", "series", (path, times_s, values, names), {})

    def points(self, path, points, *, time_s=None, frame=None):
        self._call("call", "points", (path, points), {"time_s": time_s, "frame": frame})

    def lines(self, path, strips, *, time_s=None, frame=None):
        self._call("call", "lines", (path, strips), {"time_s": time_s, "frame": frame})

    def image(self, path, image, *, frame=None, time_s=None):
        self._call("call", "image", (path, image), {"frame": frame, "time_s": time_s})

    def values(self, path, data, *, time_s=None, frame=None):
        self._call("call", "values", (path, data), {"time_s": time_s, "frame": frame})

    def text(self, path, message, level="info"):
        self._call("call", "text", (path, message, level), {})

    def metadata(self, name, data):
        self._call("call", "metadata", (name, data), {})

    def _stage_event(self, name, event, seconds):
        self._call("call", "_stage_event", (name, event, seconds), {})

    def close(self) -> None:
        """Wait until the child has made every call and closed the logs; raise the first error of a
        backend (OSError for a full disk). Safe to call twice."""
        self._end("close")

    def discard(self) -> None:
        """End quickly: the child drops the calls not made yet, keeps the MCAP, drops the .rrd."""
        self._end("discard")

    def _end(self, how: str) -> None:
        if not self._child.alive:
            return
        self._call(how)
        error: BaseException | None = None
        if self._lost is None:
            try:
                error = self._child.receive()
            except ChildGone as exc:
                self._lost = str(exc)
            except BaseException:  # a stop signal while the child writes: end it now, leave no temporary file
                self._child.end(wait_s=0.0)
                remove_temporaries(self._rrd_path)
                raise
        self._child.end()
        if error is not None:
            raise error
        if self._lost is not None and how == "close":
            raise RuntimeError(f"the process writing the logs ended unexpectedly ({self._lost}); the logs are incomplete")


# -- the child's side -------------------------------------------------------------------------------
def _serve() -> int:
    """Open the backends, make the calls in order, and at close or discard answer the first error (or
    None) and end. The end of stdin without either is a discard."""
    from .record_files import open_backends

    jobs = Jobs(urgent=lambda job: job[0] == "discard")
    recorder = None
    first_error: BaseException | None = None
    while True:
        job = jobs.next()
        how = "discard" if job is None else job[0]
        if how == "open":
            try:
                recorder = open_backends(**job[1])
            except Exception as exc:  # noqa: BLE001  (raised by the parent's close())
                first_error = exc
        elif how == "call":
            if recorder is None or first_error is not None or jobs.urgent_seen.is_set():
                continue  # after an error, or once a discard is on its way: the records are not needed
            _, method, args, kwargs = job
            try:
                getattr(recorder, method)(*args, **kwargs)
            except Exception as exc:  # noqa: BLE001
                first_error = exc
        else:  # close or discard: the last job
            if recorder is not None:
                try:
                    getattr(recorder, how)()
                except Exception as exc:  # noqa: BLE001
                    first_error = first_error or exc
            if job is not None:
                jobs.answer(None if first_error is None else picklable_error(first_error, "writing the logs"))
            os._exit(0)  # without the interpreter's teardown of rerun (0.1-0.2 s the parent would wait for)


if __name__ == "__main__":
    sys.exit(_serve())
