"""`msc replay` (placeholder until its issue lands)."""

from __future__ import annotations

import typer

from .main import app


@app.command("replay")
def replay() -> None:
    """Not available yet in this build."""
    typer.echo("msc replay is not available in this build yet", err=True)
    raise typer.Exit(2)
