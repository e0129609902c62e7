"""Recovered against true pressure for photos rendered from known pressures (sample_images/pneunet*).

    .venv/bin/python examples/check_truth.py RUN/ sample_images/pneunet/pressure_truth.json

Prints, at every photo time, the true pressure of each channel, the one in RUN/pressure.csv and the
difference as a share of the channel's peak; exit 0 always (it reports, it does not judge).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def interpolate(times: list[float], values: list[float], t: float) -> float:
    if t <= times[0]:
        return values[0]
    for (t0, v0), (t1, v1) in zip(zip(times, values), zip(times[1:], values[1:])):
        if t <= t1:
            return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return values[-1]


def main(run: Path, truth_path: Path) -> None:
    truth = json.loads(truth_path.read_text())
    with open(run / "pressure.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], [[float(x) for x in r] for r in rows[1:]]
    times = [r[0] for r in data]
    channels = truth["channels"]
    peaks = [max(abs(f["pressures_pa"][c]) for f in truth["frames"]) or 1.0 for c in range(len(channels))]
    print(f"recovered against true pressure ({truth_path}):")
    print(f"  {'photo':>5} {'t (s)':>7}  " + "  ".join(f"{name + ' true / fit kPa (% of peak)':>34}" for name in channels))
    worst = 0.0
    for k, frame in enumerate(truth["frames"]):
        cells = []
        for c, name in enumerate(channels):
            column = header.index(f"{name}_pa")
            fit = interpolate(times, [r[column] for r in data], frame["time_s"])
            true = frame["pressures_pa"][c]
            share = 100.0 * (fit - true) / peaks[c]
            worst = max(worst, abs(share))
            cells.append(f"{true / 1e3:>9.1f} / {fit / 1e3:>8.1f}  ({share:+6.2f} %)")
        print(f"  {k:>5} {frame['time_s']:>7.3g}  " + "  ".join(f"{cell:>34}" for cell in cells))
    print(f"  worst difference: {worst:.2f} % of the peak")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
