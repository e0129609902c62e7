"""The runs of a sweep: one row of parameter values per run (grid, list, random, Latin hypercube).

Pure functions of the spec: the same sweep.yaml gives the same rows, in the same order, on every
machine (numpy's PCG64 and scipy's Latin hypercube from ``design.seed``), which is what lets
``--resume`` find the rows already done.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import ndtri
from scipy.stats import qmc

from .spec import Choice, Lognormal, Normal, ParameterSpec, SweepSpec, Uniform, parameter_names

#: Draws are kept this far inside (0, 1): the normal and lognormal quantiles are infinite at the ends.
_U_MARGIN = 1e-12


@dataclass(frozen=True)
class DesignRow:
    """One run: its index in the sweep, the parameter values by name (None for the nominal run, which
    leaves the plan as it is) and the seed of its photo noise (unique per index)."""

    index: int
    values: dict[str, Any] = field(hash=False)
    nominal: bool = False
    noise_seed: int = 0


def noise_seed(seed: int, index: int) -> int:
    """A 32-bit seed for run ``index`` of a sweep with ``design.seed`` = seed (independent streams)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def quantile(dist, u: np.ndarray) -> list:
    """The values of a distribution at probabilities u (n,) in (0, 1)."""
    u = np.clip(np.asarray(u, float), _U_MARGIN, 1.0 - _U_MARGIN)
    if isinstance(dist, Uniform):
        return list(dist.low + u * (dist.high - dist.low))
    if isinstance(dist, Normal):
        return list(dist.mean + dist.std * ndtri(u))
    if isinstance(dist, Lognormal):
        s = math.sqrt(math.log1p(dist.cv ** 2))
        return list(dist.median * np.exp(s * ndtri(u)))
    if isinstance(dist, Choice):
        k = len(dist.values)
        return [dist.values[min(int(x * k), k - 1)] for x in u]
    raise TypeError(f"unknown distribution {dist!r}")


def _unit_draws(kind: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) probabilities: independent uniforms, or a Latin hypercube (one point per stratum of
    every dimension)."""
    if d == 0:
        return np.zeros((n, 0))
    if kind == "random":
        return np.random.default_rng(seed).random((n, d))
    try:
        sampler = qmc.LatinHypercube(d=d, rng=np.random.default_rng(seed))
    except TypeError:  # scipy < 1.15 names it seed
        sampler = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed))
    return sampler.random(n)


def design_rows(spec: SweepSpec) -> list[DesignRow]:
    """Every run of the sweep, in order: the nominal run first (if asked), then the design's rows."""
    params: list[ParameterSpec] = list(spec.parameters)
    names = parameter_names(params)
    kind, seed = spec.design.kind, spec.design.seed
    tables: list[dict[str, Any]]
    if kind == "grid":
        tables = [dict(zip(names, combo)) for combo in itertools.product(*(p.levels() for p in params))]
    elif kind == "list":
        n = max([len(p.levels()) for p in params if p.value is None] or [1])
        tables = [{name: (p.levels()[0] if p.value is not None else p.levels()[k]) for name, p in zip(names, params)}
                  for k in range(n)]
    else:
        n = int(spec.design.samples)
        drawn = [k for k, p in enumerate(params) if p.distribution is not None]
        u = _unit_draws(kind, n, len(drawn), seed)
        columns = {names[k]: quantile(params[k].distribution, u[:, j]) for j, k in enumerate(drawn)}
        tables = [{name: (columns[name][r] if name in columns else p.levels()[0]) for name, p in zip(names, params)}
                  for r in range(n)]
    rows = []
    if spec.design.nominal:
        rows.append(DesignRow(0, {name: None for name in names}, nominal=True, noise_seed=noise_seed(seed, 0)))
    start = len(rows)
    for k, values in enumerate(tables):
        values = {name: _plain(v) for name, v in values.items()}
        rows.append(DesignRow(start + k, values, noise_seed=noise_seed(seed, start + k)))
    return rows


def _plain(value):
    """numpy scalars as Python numbers (for YAML, JSON and parquet alike)."""
    if isinstance(value, np.generic):
        return value.item()
    return value
