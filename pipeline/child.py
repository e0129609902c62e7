"""A helper process on the other core, fed pickled jobs over a pipe (the figures, the logs).

msc's commands are single-threaded Python (the GIL), and a run's side work, drawing its figures and
encoding its logs, needs nothing but the arrays: on a two-core machine it can run beside the rest.
``Child(module)`` starts ``python -m <module>``, whose ``serve`` side reads the jobs; the parent
``send``s jobs and ``receive``s answers, in order. Both sides use pickle over the child's stdin and
stdout (the child's own stdout goes to stderr, so that nothing a library prints reaches the pipe).

The child ignores the stop signals (SIGINT, SIGTERM, SIGHUP): a Ctrl-C reaches the whole process
group, and the parent, which handles the signal, decides what the child still does. At the end of its stdin (the parent closed it,
or died) the child ends.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

#: Seconds that ending a child waits for it to exit by itself once its work is done, before it is killed.
EXIT_WAIT_S = 2.0


class ChildGone(Exception):
    """The child could not be started, died, or closed its end of the pipe."""


class Child:
    """The parent's side: one child process of ``python -m module``."""

    def __init__(self, module: str) -> None:
        try:
            self._proc: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-m", module], stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True)
        except OSError as exc:  # no process to be had (the caller does the work itself)
            raise ChildGone(str(exc)) from exc

    @property
    def alive(self) -> bool:
        return self._proc is not None

    def send(self, job: Any) -> None:
        """Pickle one job to the child. Raises ChildGone when it is gone."""
        if self._proc is None:
            raise ChildGone("the child has ended")
        data = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)  # first: an object pickle refuses sends nothing
        try:
            self._proc.stdin.write(data)
            self._proc.stdin.flush()
        except (OSError, ValueError) as exc:
            self.end(wait_s=0.0)
            raise ChildGone(str(exc)) from exc

    def receive(self) -> Any:
        """The child's next answer (blocks). Raises ChildGone when it died before answering."""
        if self._proc is None:
            raise ChildGone("the child has ended")
        try:
            return pickle.load(self._proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            self.end(wait_s=0.0)
            raise ChildGone(str(exc) or "the child ended without answering") from exc

    def end(self, wait_s: float = EXIT_WAIT_S) -> None:
        """Close the pipe (the child's end of its jobs), wait up to ``wait_s`` for it to exit, then kill
        it; safe to call twice."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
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


class Jobs:
    """The child's side: jobs read from stdin by a thread as soon as they come (so that the parent's
    writes of large arrays never wait for the work), taken in order with ``next()``; ``None`` is the
    end of stdin. ``urgent(job)`` (optional) marks a job that the reader sees at once: ``urgent_seen``
    is set when one has been read, whatever is queued before it."""

    def __init__(self, urgent: Callable[[Any], bool] | None = None) -> None:
        for name in ("SIGINT", "SIGTERM", "SIGHUP"):
            if hasattr(signal, name):
                signal.signal(getattr(signal, name), signal.SIG_IGN)
        self._in = sys.stdin.buffer
        self._answers = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # whatever a library prints goes to stderr, not the pipe
        self._queue: deque = deque()
        self._ready = threading.Condition()
        self._urgent = urgent
        self.urgent_seen = threading.Event()
        threading.Thread(target=self._read, name="msc-child-jobs", daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                job = pickle.load(self._in)
            except (EOFError, OSError, pickle.UnpicklingError):
                job = None
            if job is not None and self._urgent is not None and self._urgent(job):
                self.urgent_seen.set()
            with self._ready:
                self._queue.append(job)
                self._ready.notify()
            if job is None:
                return

    def waiting(self) -> bool:
        """Whether a job (or the end of stdin) is there to be taken without waiting."""
        with self._ready:
            return bool(self._queue)

    def next(self) -> Any:
        with self._ready:
            while not self._queue:
                self._ready.wait()
            return self._queue.popleft()

    def answer(self, value: Any) -> None:
        """Send one answer to the parent; when the parent is gone, end at once."""
        try:
            pickle.dump(value, self._answers, protocol=pickle.HIGHEST_PROTOCOL)
            self._answers.flush()
        except OSError:
            os._exit(0)


def picklable_error(exc: BaseException, doing: str) -> BaseException:
    """``exc`` if it survives pickling (the parent raises it as it is), else a RuntimeError that names it."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{doing}: {type(exc).__name__}: {exc}")
