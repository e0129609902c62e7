"""A second process that draws a run's figures while the first one goes on (``msc control --figures``).

Drawing the figures of a run (matplotlib's import, then about 0.1 s a figure) is work that needs
nothing but the arrays: on a machine with two cores it can run beside the rest of the run (the logs,
the tables). ``FigureProcess()`` starts ``python -m msc.pipeline.figure_process`` at once, which
imports matplotlib while the run computes; ``figures.background(process)`` makes the FigureWriters
of the run send it their figures as recipes (``figures.Deferred``: a plot function's name and its
arguments, pickled over a pipe); ``wait()`` returns when every figure is written, atomically, by
the same ``FigureWriter`` code as in one process, and raises the first error of one, as drawing it
here would have. If the process cannot be started or dies, the figures it did not write are drawn
here instead: the run's outputs never depend on it.

Used as a context manager: leaving the block on an exception (a failed run, a stop signal) ends the
process at once, before the caller files the run folder away, so that nothing writes into it later.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from .atomic import remove_temporaries
from .child import Child, ChildGone, Jobs, picklable_error


class FigureProcess:
    """Draws figures in a child process; see the module docstring."""

    def __init__(self) -> None:
        self._pending: list[tuple[Path, str, Any]] = []
        self._submitted: list[Path] = []  # every figure sent, for the temporary files of a killed child
        try:
            self._child: Child | None = Child("msc.pipeline.figure_process")
        except ChildGone:  # no process to be had: the figures are drawn here
            self._child = None

    # -- the parent's side ---------------------------------------------------------------------------
    def submit(self, path: Path, fmt: str, recipe) -> None:
        """Send one figure (a ``figures.Deferred``) to be written at ``path`` in format ``fmt``."""
        job = (Path(path).absolute(), fmt, recipe)
        self._pending.append(job)
        self._submitted.append(job[0])
        if self._child is None:
            return
        try:
            self._child.send(job)
        except ChildGone:  # wait() draws the rest here
            self._lost()

    def wait(self) -> list[Path]:
        """Block until every submitted figure is written; return their paths. Raises the first error
        that writing one raised (OSError for a full disk, as in one process)."""
        done: list[Path] = []
        first_error: BaseException | None = None
        pending, self._pending = self._pending, []
        for path, fmt, recipe in pending:
            reply = self._reply()
            if reply is None:  # the process is gone (or never started): this one is drawn here
                try:
                    _write(path, fmt, recipe)
                except Exception as exc:  # noqa: BLE001  (the first error is raised below, after the rest)
                    first_error = first_error or exc
                done.append(path)
                continue
            ok, value = reply
            if not ok and first_error is None:
                first_error = value
            done.append(path)
        if first_error is not None:
            raise first_error
        return done

    def _reply(self):
        if self._child is None:
            return None
        try:
            return self._child.receive()
        except ChildGone:
            self._lost()
            return None

    def _lost(self) -> None:
        """The child died: forget it (what it did not answer is drawn here)."""
        child, self._child = self._child, None
        if child is not None:
            child.end(wait_s=0.0)
            self._remove_temporaries()

    def close(self) -> None:
        """Let the child finish (its work is done after wait()) and reap it."""
        child, self._child = self._child, None
        if child is not None:
            child.end()

    def kill(self) -> None:
        """End the child at once, whatever it is doing (a failed or stopped run)."""
        child, self._child = self._child, None
        if child is not None:
            child.end(wait_s=0.0)
            self._remove_temporaries()
        self._pending = []

    def _remove_temporaries(self) -> None:
        """A child killed while it drew leaves its temporary file beside the figure (SIGKILL runs no
        cleanup): removed here, so that a stopped run's folder holds only whole files."""
        for path in self._submitted:
            try:
                remove_temporaries(path)
            except OSError:
                pass

    def __enter__(self) -> "FigureProcess":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.kill()


def _write(path: Path, fmt: str, recipe) -> None:
    from .figures import FigureWriter

    with FigureWriter(path.parent, fmt) as writer:
        writer.save(recipe.build(), path.stem)


# -- the child's side -------------------------------------------------------------------------------
def _serve() -> int:
    """Write each (path, format, recipe) job's figure, answer (True, path) or (False, the exception), in
    order; end at the end of stdin. One FigureWriter per folder and format for the whole run, so that a
    PNG is encoded on its thread while the next figure is drawn; a job is answered once its file is whole,
    and the oldest one is waited for whenever no new job is there to draw."""
    from collections import deque
    from concurrent.futures import Future

    jobs = Jobs()
    from . import figures

    figures.preload()
    writers: dict[tuple[Path, str], figures.FigureWriter] = {}
    written: deque[tuple[Path, Future]] = deque()  # drawn, in order, not answered yet
    def answer_oldest() -> None:
        path, future = written.popleft()
        try:
            jobs.answer((True, future.result()))
        except Exception as exc:  # noqa: BLE001  (handed to the parent, which raises it)
            jobs.answer((False, picklable_error(exc, f"drawing {path.name}")))

    while True:
        if written and (written[0][1].done() or not jobs.waiting()):
            answer_oldest()
            continue
        job = jobs.next()
        if job is None:  # the end: answer what is left, then end without the interpreter's teardown
            while written:
                answer_oldest()
            os._exit(0)  # (of matplotlib: 0.2-0.5 s that the parent would wait for)
        path, fmt, recipe = job
        try:
            writer = writers.get((path.parent, fmt))
            if writer is None:
                writer = writers[(path.parent, fmt)] = figures.FigureWriter(path.parent, fmt)
            future = writer.save_future(recipe.build(), path.stem)
        except Exception as exc:  # noqa: BLE001
            future = Future()
            future.set_exception(exc)
        written.append((path, future))


if __name__ == "__main__":
    sys.exit(_serve())
