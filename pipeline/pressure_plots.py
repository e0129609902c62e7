"""PNG plots of the pressure stage (matplotlib's object API on the Agg canvas: no pyplot state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path


def _save(fig, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=120)


def plot_pressure_outputs(result, out_dir: Path) -> list[str]:
    """pressure.png (channels vs time, kPa), pressure_residual.png, and pressure_tracking.png."""
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    t_ms = 1e3 * np.asarray(result.times_s)
    names = []

    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for k, name in enumerate(result.channel_names):
        ax.plot(t_ms, 1e-3 * result.pressures_pa[:, k], label=name)
    for key, style in (("min_pa", ":"), ("max_pa", "--")):
        if result.bounds.get(key) is not None:
            ax.axhline(1e-3 * result.bounds[key], color="0.4", ls=style, lw=1, label=key.replace("_pa", " bound"))
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("pressure (kPa)")
    ax.set_title(f"Actuation pressure ({result.mode})")
    if len(result.channel_names) <= 12:
        ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    _save(fig, out_dir / "pressure.png")
    names.append("pressure.png")

    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t_ms, result.residual)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("|Q_sd - beta p| / |Q_sd|")
    ax.set_ylim(bottom=0)
    ax.set_title(f"Share of the generalized force left unexplained (run: {result.pressure_residual:.3g})")
    ax.grid(alpha=0.3)
    _save(fig, out_dir / "pressure_residual.png")
    names.append("pressure_residual.png")

    if result.position_error_m is not None:
        fig = Figure(figsize=(7, 3.5), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(1e3 * result.forward_times_s, 1e3 * result.position_error_m)
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("max node position error (mm)")
        ax.set_title("Forward simulation with the pressure alone vs the desired motion")
        ax.grid(alpha=0.3)
        _save(fig, out_dir / "pressure_tracking.png")
        names.append("pressure_tracking.png")
    return names
