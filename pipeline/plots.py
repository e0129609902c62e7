"""PNG plots of a control run (the only module that imports matplotlib; Agg backend, no display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .ancf import Mesh, body_outline, position_at  # noqa: E402
from .atomic import atomic_path  # noqa: E402

MS = 1e3  # s -> ms for axes


def _save(fig, path: Path) -> None:
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def node_displacements(path: Path, mesh: Mesh, times_s, q, fwd_times_s=None, fwd_q=None, n_snapshots: int = 6) -> None:
    """Centreline and nodes at several times, inverse (solid) and forward (dashed): like Fig. 7."""
    fig, ax = plt.subplots(figsize=(6, 5))
    picks = np.linspace(0, len(times_s) - 1, n_snapshots).round().astype(int)
    x1 = np.linspace(0.0, mesh.length_m, 81)
    cmap = plt.get_cmap("viridis")
    for j, k in enumerate(picks):
        color = cmap(j / max(1, n_snapshots - 1))
        line = position_at(mesh, q[k], x1, np.zeros_like(x1))
        nodes = q[k].reshape(-1, 6)[:, :2]
        ax.plot(line[:, 0], line[:, 1], "-", color=color, label=f"t = {times_s[k] * MS:.1f} ms")
        ax.plot(nodes[:, 0], nodes[:, 1], "o", color=color, ms=3)
        if fwd_q is not None:
            kf = int(np.argmin(np.abs(fwd_times_s - times_s[k])))
            fl = position_at(mesh, fwd_q[kf], x1, np.zeros_like(x1))
            ax.plot(fl[:, 0], fl[:, 1], "--", color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title("Centreline over time (solid: inverse, dashed: forward)")
    ax.legend(fontsize=7)
    _save(fig, path)


def gradient_norms(path: Path, which: str, times_s, q, fwd_times_s=None, fwd_q=None, nodes=(5, 9)) -> None:
    """|r_x| or |r_y| at the given (1-based) nodes, inverse vs forward: like Figs. 8-11, 15, 18."""
    off = {"r_x": 2, "r_y": 4}[which]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    n_nodes = q.shape[1] // 6
    for n in nodes:
        if n > n_nodes:
            continue
        d = 6 * (n - 1) + off
        ax.plot(times_s * MS, np.linalg.norm(q[:, d:d + 2], axis=1), "-", label=f"node {n} inverse")
        if fwd_q is not None:
            ax.plot(fwd_times_s * MS, np.linalg.norm(fwd_q[:, d:d + 2], axis=1), "--", label=f"node {n} forward")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel(f"|{which}| (-)")
    ax.set_title(f"Norm of {which} = dr/d{'x1' if which == 'r_x' else 'x2'}")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, path)


def final_shape(path: Path, mesh: Mesh, q0, q_end, fwd_q_end=None) -> None:
    """Initial and final body outlines: like Figs. 12, 16, 19."""
    fig, ax = plt.subplots(figsize=(6, 5))
    for q, style, label in ((q0, "-", "initial"), (q_end, "-", "final (inverse)")):
        o = body_outline(mesh, q, 81)
        ax.plot(o[:, 0], o[:, 1], style, label=label)
    if fwd_q_end is not None:
        o = body_outline(mesh, fwd_q_end, 81)
        ax.plot(o[:, 0], o[:, 1], "k--", lw=0.8, label="final (forward)")
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.legend(fontsize=7)
    ax.set_title("Body outline")
    _save(fig, path)


def node_forces(path: Path, times_s, actuation, node: int = 5) -> None:
    """The six generalized actuation forces of one (1-based) node over time: like Fig. 22."""
    names = ("F_x (N)", "F_y (N)", "F_rx1 (N m)", "F_rx2 (N m)", "F_ry1 (N m)", "F_ry2 (N m)")
    d = 6 * (node - 1)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for j, name in enumerate(names):
        ax.plot(times_s * MS, actuation[:, d + j], label=name)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("generalized force")
    ax.set_title(f"Actuation forces Q_ca at node {node}")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    _save(fig, path)


def tracking_error(path: Path, times_s, position_error_m) -> None:
    """Max node position error of the forward check over time."""
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.semilogy(times_s * MS, np.maximum(position_error_m.max(axis=1), 1e-18))
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("max |r_fwd - r_inv| (m)")
    ax.set_title("Forward-check tracking error")
    ax.grid(alpha=0.3)
    _save(fig, path)
