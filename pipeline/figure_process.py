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
import pickle
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from .atomic import remove_temporaries

#: Seconds that closing waits for the process to exit once its work is done, before it is killed.
EXIT_WAIT_S = 2.0


class FigureProcess:
    """Draws figures in a child process; see the module docstring."""

    def __init__(self) -> None:
        self._pending: list[tuple[Path, str, Any]] = []
        self._submitted: list[Path] = []  # every figure sent, for the temporary files of a killed child
        self._proc: subprocess.Popen | None = None
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "msc.pipeline.figure_process"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, close_fds=True)
        except OSError:  # no process to be had: the figures are drawn here
            self._proc = None

    # -- the parent's side ---------------------------------------------------------------------------
    def submit(self, path: Path, fmt: str, recipe) -> None:
        """Send one figure (a ``figures.Deferred``) to be written at ``path`` in format ``fmt``."""
        job = (Path(path).absolute(), fmt, recipe)
        self._pending.append(job)
        self._submitted.append(job[0])
        if self._proc is None:
            return
        try:
            pickle.dump(job, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.flush()
        except (OSError, ValueError):  # the process is gone: wait() draws the rest here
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
        if self._proc is None:
            return None
        try:
            return pickle.load(self._proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError):
            self._lost()
            return None

    def _lost(self) -> None:
        """The child died: forget it (what it did not answer is drawn here)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            _end(proc, wait_s=0.0)
            self._remove_temporaries()

    def close(self) -> None:
        """Let the child finish (its work is done after wait()) and reap it."""
        proc, self._proc = self._proc, None
        if proc is not None:
            _end(proc, wait_s=EXIT_WAIT_S)

    def kill(self) -> None:
        """End the child at once, whatever it is doing (a failed or stopped run)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            _end(proc, wait_s=0.0)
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


def _end(proc: subprocess.Popen, wait_s: float) -> None:
    for stream in (proc.stdin, proc.stdout):
        try:
            stream.close()
        except OSError:
            pass
    if wait_s > 0:
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            pass
    proc.kill()
    proc.wait()


def _write(path: Path, fmt: str, recipe) -> None:
    from .figures import FigureWriter

    with FigureWriter(path.parent, fmt) as writer:
        writer.save(recipe.build(), path.stem)


# -- the child's side -------------------------------------------------------------------------------
def _serve() -> int:
    """Read (path, format, recipe) jobs from stdin, write each figure, answer (True, path) or (False,
    the exception) on the original stdout, in order; end at the end of stdin."""
    for name in ("SIGINT", "SIGHUP"):  # the parent decides when this process ends (a Ctrl-C reaches both)
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    jobs_in = sys.stdin.buffer
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # whatever a library prints goes to stderr, not the pipe
    jobs: list = []
    ready = threading.Condition()

    def read() -> None:  # at once, so that the parent's writes of large arrays never wait for a drawing
        while True:
            try:
                job = pickle.load(jobs_in)
            except (EOFError, OSError, pickle.UnpicklingError):
                job = None
            with ready:
                jobs.append(job)
                ready.notify()
            if job is None:
                return

    threading.Thread(target=read, name="msc-figure-jobs", daemon=True).start()
    from . import figures

    figures.preload()
    while True:
        with ready:
            while not jobs:
                ready.wait()
            job = jobs.pop(0)
        if job is None:  # every figure is written and answered: end without the interpreter's teardown
            os._exit(0)  # (of matplotlib and numba: 0.2-0.5 s that the parent would wait for)
        path, fmt, recipe = job
        try:
            _write(path, fmt, recipe)
            answer = (True, path)
        except Exception as exc:  # noqa: BLE001  (handed to the parent, which raises it)
            try:
                pickle.dumps(exc)
                answer = (False, exc)
            except Exception:  # noqa: BLE001
                answer = (False, RuntimeError(f"drawing {path.name}: {type(exc).__name__}: {exc}"))
        try:
            pickle.dump(answer, answers, protocol=pickle.HIGHEST_PROTOCOL)
            answers.flush()
        except OSError:  # the parent is gone
            os._exit(0)


if __name__ == "__main__":
    sys.exit(_serve())
