"""What every msc command shares: exit codes, -q/-v, one-line messages, progress, broken pipes and
the crash folder of an internal error. Light to import (rich is loaded when a progress
bar is drawn), so that `msc --help` stays fast."""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Callable
from typing import Annotated, NoReturn

import typer

#: The exit codes of every command (README "Exit codes").
EXIT_OK, EXIT_INPUT, EXIT_USAGE, EXIT_NUMERICAL, EXIT_INTERNAL = 0, 1, 2, 3, 4

#: Set by -v: the console script prints the traceback of an internal error.
VERBOSE = {"on": False}
#: The message of a run that ran out of memory (exit 1: the input asks for more than the machine has).
OUT_OF_MEMORY = ("out of memory: the run needs more memory than is available; make it smaller (fewer elements or "
                 "photos; msc control: a longer output.sample_interval_s or solver.time_step_s, or a shorter motion)")
#: Set by a command that filed its failed run in a folder: where the console script writes the
#: traceback of an internal error (cli.main._report_bug).
CRASH: dict = {"folder": None}


def _verbose_callback(value: bool) -> bool:
    if value:
        VERBOSE["on"] = True
    return value


Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="Print only warnings and errors: no progress, no summary.")]
Verbose = Annotated[bool, typer.Option(
    "--verbose", "-v", callback=_verbose_callback,
    help="Print more: every file written, per-stage times, the traceback of an internal error.")]


def fail(message: str, code: int = EXIT_INPUT) -> NoReturn:
    """``error: <message>`` on stderr, then exit with ``code`` (no traceback)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def warn(message: str) -> None:
    typer.echo(f"warning: {message}", err=True)


def check_quiet_verbose(quiet: bool, verbose: bool) -> None:
    if quiet and verbose:
        fail("give -q (quiet) or -v (verbose), not both", EXIT_USAGE)


def pipe_safe(command: Callable) -> Callable:
    """A command whose reader closed the pipe (``msc replay ... | head``) stops writing and exits 0
    quietly instead of printing a Broken pipe error."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except BrokenPipeError:
            try:  # later flushes (at exit) would raise again: point stdout at /dev/null
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError):
                pass
            raise typer.Exit(EXIT_OK) from None

    return wrapper


def stderr_is_terminal() -> bool:
    """True when progress can be drawn as a live bar (stderr is a terminal that is not 'dumb')."""
    try:
        return sys.stderr.isatty() and os.environ.get("TERM", "") != "dumb"
    except (AttributeError, ValueError):
        return False


class Progress:
    """Progress on stderr: a rich bar per stage on a terminal, plain lines when piped, nothing with -q.

    ``progress(stage, fraction)`` (msc control's stages: 0 starts, 1 ends) and ``step(label)`` (one
    unit of a counted task, e.g. a photo) both work; use it as a context manager so that a live bar
    is closed before the command prints its summary.
    """

    PLAIN_INTERVAL_S = 10.0  # piped: a percentage line at most this often, on stages that take long

    def __init__(self, quiet: bool = False, live: bool | None = None):
        self.quiet = quiet
        self.live = (stderr_is_terminal() if live is None else live) and not quiet
        self._bar = None
        self._tasks: dict[str, int] = {}
        self._start: dict[str, float] = {}
        self._last_line = 0.0
        self._counts: dict[str, int] = {}

    def __enter__(self) -> "Progress":
        if self.live:
            from rich.console import Console
            from rich.progress import BarColumn, Progress as RichProgress, TaskProgressColumn, TextColumn, \
                TimeElapsedColumn

            self._bar = RichProgress(TextColumn("  {task.description:<12}"), BarColumn(), TaskProgressColumn(),
                                     TimeElapsedColumn(), TextColumn("{task.fields[note]}"),
                                     console=Console(stderr=True), transient=False)
            self._bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def _task(self, stage: str, total: float | None) -> int:
        if stage not in self._tasks:
            self._tasks[stage] = self._bar.add_task(stage, total=total, note="")
        return self._tasks[stage]

    def __call__(self, stage: str, fraction: float) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        self._start.setdefault(stage, now)
        if self._bar is not None:
            task = self._task(stage, 1.0)
            self._bar.update(task, completed=min(1.0, max(0.0, fraction)))
            return
        if fraction >= 1.0:
            print(f"  {stage:<10} done in {now - self._start[stage]:8.3f} s", file=sys.stderr, flush=True)
        elif now - self._start[stage] > self.PLAIN_INTERVAL_S and now - self._last_line > self.PLAIN_INTERVAL_S:
            self._last_line = now
            print(f"  {stage:<10} {100 * fraction:5.1f} %", file=sys.stderr, flush=True)

    def step(self, stage: str, label: str, seconds: float, total: int | None = None, unit: str = "photo") -> None:
        """One ``unit`` of ``stage`` done (e.g. photo ``label`` in ``seconds``); ``total`` if known."""
        if self.quiet:
            return
        self._counts[stage] = self._counts.get(stage, 0) + 1
        k = self._counts[stage]
        if self._bar is not None:
            task = self._task(stage, total)
            self._bar.update(task, completed=k, note=label)
            return
        print(f"{stage}: {unit} {k} ({label}) {seconds:.2f} s", file=sys.stderr, flush=True)
