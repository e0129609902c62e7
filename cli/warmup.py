"""`msc warmup`: compile the numerical kernels once, so the first real run is not seconds slower."""

from __future__ import annotations

import time

import typer

from .main import app


@app.command("warmup")
def warmup() -> None:
    """Compile (or load from the cache) every compiled kernel msc control uses.

    Run it once after installing: numba compiles each kernel on first use and keeps the result in
    its cache, so a fresh install's first run would otherwise take 3-9 s longer. Safe to run again
    (then it only loads the cache, about a second).

    Example: msc warmup
    """
    from pipeline.warmup import warm_up

    t0 = time.perf_counter()
    for what, seconds in warm_up():
        typer.echo(f"  {what:<8} {seconds:6.2f} s")
    typer.echo(f"msc kernels ready in {time.perf_counter() - t0:.2f} s")
