"""The ``msc`` command: ``msc reconstruct``, ``msc control``, ``msc replay``."""

from __future__ import annotations

import os
import sys
from typing import Annotated

import typer

from pipeline import __version__

app = typer.Typer(
    name="msc",
    help="Motion and shape control of soft robots: from photos and a motion plan to an air-pressure schedule.\n\n"
    "Example: msc reconstruct sample_images/pneunet --length 0.112 --out run/shapes.json; "
    "msc control run/plan.yaml --out run/; msc replay run/run.mcap",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"msc {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """msc: motion and shape control of soft robots (Eldeeb, Zhang & Shabana, Nonlinear Dyn. 2021)."""


from . import control, reconstruct, replay, warmup  # noqa: E402  (each registers its command on app)

#: BLAS libraries whose thread count msc pins to one (unless the user set it): msc's dense systems are
#: small (48-400 unknowns per sample), where two OpenBLAS threads fight each other and the compiled
#: kernels' own threads (one competing process doubled a wall time); the large systems are banded
#: and solved in the compiled loops.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def run() -> None:
    """The ``msc`` console script: the typer app with one BLAS thread, and a fast exit.

    Every command closes its logs and output files before it returns, so after flushing stdout and
    stderr the process ends with os._exit: the interpreter's teardown of numba, scipy and rerun took
    0.2-0.5 s per run and does nothing msc needs.
    """
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    code = 0
    try:
        app()
    except SystemExit as exc:
        if exc.code is None:
            code = 0
        elif isinstance(exc.code, int):
            code = exc.code
        else:  # sys.exit("message"): print it as Python would
            print(exc.code, file=sys.stderr)
            code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more can be said
            pass
    os._exit(code)


__all__ = ["app", "control", "reconstruct", "replay", "run", "warmup"]
