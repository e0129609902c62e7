"""`msc reconstruct` (placeholder until its issue lands)."""

from __future__ import annotations

import typer

from .main import app


@app.command("reconstruct")
def reconstruct() -> None:
    """Not available yet in this build."""
    typer.echo("msc reconstruct is not available in this build yet", err=True)
    raise typer.Exit(2)
