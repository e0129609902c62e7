"""Marker mode: coloured dots on the body at known material positions (``markers.csv``, column x1 in m)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from . import imaging
from .geometry import arc_length
from .options import ExtractionError

#: A dot differs from the body's median colour (Lab a, b) by at least this much, and by at least
#: DOT_SPREAD_FACTOR times the body's own robust colour spread: a pale, low-saturation body has a noisy
#: hue, which the old hue test took for dots (issue 13, case 12); its a, b stay close together.
DOT_MIN_CHROMA_DISTANCE = 20.0
DOT_SPREAD_FACTOR = 6.0
#: Dots smaller than this (px, working image), or than this share of the largest dot, are noise.
DOT_MIN_AREA_PX = 6
DOT_MIN_AREA_SHARE = 0.2


def read_markers(folder: Path) -> NDArray:
    """Sorted x1 (m) of the dots listed in ``folder/markers.csv``."""
    table = folder / "markers.csv"
    if not table.is_file():
        raise ExtractionError(f"{folder}: marker mode needs markers.csv with an x1 column (m along the rest body), "
                              "one row per dot")
    try:
        with open(table, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
        x1 = np.sort(np.array([float(r["x1"]) for r in rows]))
    except (OSError, UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError):
        raise ExtractionError(f"{table}: needs a numeric x1 column (m), one row per dot") from None
    if not np.all(np.isfinite(x1)):
        raise ExtractionError(f"{table}: needs a numeric x1 column (m), one row per dot (finite numbers)")
    return x1


def find_dots(img: NDArray, mask: NDArray) -> NDArray:
    """Centroids (m, 2) in px of coloured dots inside a body mask (0/255) of the same image."""
    lab = imaging.to_lab(img)
    inside = imaging.erode(mask, 3) > 0
    if not inside.any():
        return np.zeros((0, 2))
    ab = lab[..., 1:]
    body_ab = np.median(ab[inside], axis=0)
    distance = np.hypot(*(ab - body_ab).transpose(2, 0, 1))
    spread = 1.4826 * float(np.median(distance[inside]))  # the body's own colour noise (robust sigma)
    threshold = max(DOT_MIN_CHROMA_DISTANCE, DOT_SPREAD_FACTOR * spread)
    dots = (inside & (distance > threshold)).astype(np.uint8) * 255
    labels, areas, _ = imaging.components(dots)
    if not len(areas):
        return np.zeros((0, 2))
    big = np.flatnonzero((areas >= DOT_MIN_AREA_PX) & (areas >= DOT_MIN_AREA_SHARE * areas.max())) + 1
    vs, us = np.nonzero(np.isin(labels, big))
    which = labels[vs, us]
    counts = np.bincount(which, minlength=int(labels.max()) + 1)[big]
    centroids = np.stack([np.bincount(which, weights=us, minlength=int(labels.max()) + 1)[big],
                          np.bincount(which, weights=vs, minlength=int(labels.max()) + 1)[big]], 1)
    return centroids / counts[:, None]


def dot_arcs(dots_px: NDArray, centreline_px: NDArray, n_markers: int, where: str) -> NDArray:
    """Sorted arc lengths (px) along the centreline of the dots nearest to it; the count must match."""
    if len(dots_px) != n_markers:
        raise ExtractionError(f"{where}: found {len(dots_px)} marker dots, markers.csv lists {n_markers}; "
                              "make every dot visible or fix markers.csv")
    _, k = cKDTree(centreline_px).query(dots_px)
    return np.sort(arc_length(centreline_px)[k])
