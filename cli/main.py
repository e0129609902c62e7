"""The ``msc`` command: ``msc reconstruct``, ``msc control``, ``msc replay``."""

from __future__ import annotations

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


from . import control, reconstruct, replay  # noqa: E402  (each registers its command on app)

__all__ = ["app", "control", "reconstruct", "replay"]
