"""Inextensible, unshearable elastica of a cantilever under a fixed-direction tip load (scipy solve_bvp).

Nondimensional arc length s in [0, 1], tangent angle theta(s) measured from the undeformed axis,
load P perpendicular to the undeformed axis, k = P L^2 / (E I). Moment balance EI theta' = P (x_tip - x):
    theta'' = -k cos(theta),  theta(0) = 0,  theta'(1) = 0,  x' = cos(theta),  y' = sin(theta).
Independent of pipeline.ancf.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.integrate import solve_bvp


@lru_cache(maxsize=None)
def cantilever_tip(k: float, tol: float = 1e-10) -> tuple[float, float, float]:
    """(u/L, v/L, theta_tip) for load parameter k: tip shortening, tip deflection, tip angle (rad)."""
    s = np.linspace(0.0, 1.0, 201)
    guess = np.zeros((4, s.size))
    guess[2] = s
    # continuation in k from the small-load solution: every step starts from the previous one
    for kk in np.linspace(0.0, k, max(2, int(np.ceil(k)) + 1))[1:]:

        def rhs(_s, y, kk=kk):
            theta, dtheta, _x, _y = y
            return np.vstack([dtheta, -kk * np.cos(theta), np.cos(theta), np.sin(theta)])

        def bc(ya, yb):
            return np.array([ya[0], yb[1], ya[2], ya[3]])

        sol = solve_bvp(rhs, bc, s, guess, tol=tol, max_nodes=100000)
        if not sol.success:
            raise RuntimeError(f"elastica solve_bvp failed at k = {kk}: {sol.message}")
        s, guess = sol.x, sol.y
    theta_tip, _, x_tip, y_tip = sol.y[:, -1]
    return float(1.0 - x_tip), float(y_tip), float(theta_tip)
