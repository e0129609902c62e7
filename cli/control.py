"""`msc control` (placeholder until its issue lands)."""

from __future__ import annotations

import typer

from .main import app


@app.command("control")
def control() -> None:
    """Not available yet in this build."""
    typer.echo("msc control is not available in this build yet", err=True)
    raise typer.Exit(2)
