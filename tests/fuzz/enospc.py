"""Run the msc console entry point with a simulated full disk (or I/O error):
``python tests/fuzz/enospc.py BYTES ERRNO msc-args...``.

Every file opened for writing through Python (``open``, ``io.open``, ``Path.write_*``, ``os.write`` on a
file descriptor msc opened) shares one budget of BYTES; the write that exceeds it, and every write
after it, raises ``OSError(ERRNO)`` (ENOSPC, EIO, EDQUOT), as a real full disk does. Writes to stdout
and stderr are not counted. This is the variant of the tmpfs cases that runs everywhere (no mount).
"""

from __future__ import annotations

import builtins
import errno as errno_module
import io
import os
import sys


class _Budget:
    def __init__(self, limit: int, code: int) -> None:
        self.left, self.code = limit, code

    def take(self, n: int) -> None:
        if n <= 0:
            return
        if self.left < n:
            self.left = -1
            raise OSError(self.code, os.strerror(self.code))
        self.left -= n


class _Writer:
    """A file object whose writes draw on the budget; everything else is the real file's."""

    def __init__(self, real, budget: _Budget) -> None:
        object.__setattr__(self, "_real", real)
        object.__setattr__(self, "_budget", budget)

    def write(self, data):
        self._budget.take(len(data))
        return self._real.write(data)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def __getattr__(self, name):
        return getattr(self._real, name)

    def __setattr__(self, name, value):
        setattr(self._real, name, value)

    def __enter__(self):
        self._real.__enter__()
        return self

    def __exit__(self, *exc):
        return self._real.__exit__(*exc)

    def __iter__(self):
        return iter(self._real)


def install(limit: int, code: int) -> None:
    budget = _Budget(limit, code)
    real_open, real_write = builtins.open, os.write

    def open_(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        if any(c in mode for c in "wax+") and not (isinstance(file, int) and file in (1, 2)):
            return _Writer(f, budget)
        return f

    def write_(fd, data):
        if fd not in (1, 2):
            budget.take(len(data))
        return real_write(fd, data)

    builtins.open = open_
    io.open = open_
    os.write = write_


def main() -> None:
    limit, name = int(sys.argv[1]), sys.argv[2]
    install(limit, getattr(errno_module, name))
    sys.argv = ["msc", *sys.argv[3:]]
    from msc.cli.main import run

    run()


if __name__ == "__main__":
    main()
