"""The errors msc raises on purpose, one base class per exit code of the CLI (README "Exit codes").

* ``InputError`` (exit 1): a file, photo, field or option that cannot be used; the message names it
  and says what to do. Stage-specific subclasses (PlanError, ExtractionError, ...) derive from it.
* ``ConvergenceError`` (exit 3): a numerical solve that failed; the message says where (the time or
  load step) and what to change.

Anything else that escapes is a bug (exit 4, "please report").
"""

from __future__ import annotations


class MscError(Exception):
    """Base of every error msc raises on purpose."""


class InputError(MscError, ValueError):
    """Bad input: the message names the file, field, line, image or option, and says what to do."""


class ConvergenceError(MscError, RuntimeError):
    """A Newton solve did not converge; the message says where and what to try."""


class Interrupted(BaseException):
    """The run was stopped by a signal (SIGINT: Ctrl-C, SIGTERM, SIGHUP); exit code 128 + the signal number.

    A BaseException, like KeyboardInterrupt, so that no ``except Exception`` of a stage swallows it, but
    not a KeyboardInterrupt, which the command-line framework would turn into exit 1. Raised by the
    handlers that ``cli.main.run`` installs; every ``with`` block closes its logs on the way out.
    """

    def __init__(self, signum: int, name: str) -> None:
        super().__init__(f"interrupted by {name}")
        self.signum = signum
        self.name = name

    @property
    def exit_code(self) -> int:
        return 128 + self.signum
