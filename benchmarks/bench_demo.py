"""examples/demo.sh command by command: wall seconds of each (median of several runs, warm numba cache),
and the stage seconds of `msc control` from its summary.json.

Run: .venv/bin/python benchmarks/bench_demo.py [--runs 5]

The machine's other load shows as a wide min-max: quote the medians, and compare two versions run by
run on the same machine. Run `msc warmup` once first (the first run compiles for ~20 s).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHOTOS = ROOT / "sample_images" / "pneunet_ramp"


def _msc() -> list[str]:
    exe = Path(sys.executable).with_name("msc")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "msc.cli.main"]


def one_demo(run: Path) -> dict[str, float]:
    """Run the demo's commands in `run`; wall seconds of each, and control's stage seconds."""
    msc = _msc()
    steps = [
        ("reconstruct", msc + ["reconstruct", str(PHOTOS), "--length", "0.112", "--elements", "16",
                               "--out", str(run / "shapes.json")]),
        ("control", msc + ["control", str(run / "plan.yaml"), "--out", str(run), "--figures", "png"]),
        ("export", msc + ["export", str(run), "--rate", "500", "--units", "kPa"]),
        ("check_truth", [sys.executable, str(ROOT / "examples" / "check_truth.py"), str(run),
                         str(PHOTOS / "pressure_truth.json")]),
    ]
    run.mkdir(parents=True, exist_ok=True)
    shutil.copy(PHOTOS / "plan.yaml", run / "plan.yaml")
    out: dict[str, float] = {}
    for name, cmd in steps:
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out[name] = time.perf_counter() - t0
    out["demo (sum)"] = sum(out.values())
    stages = json.loads((run / "summary.json").read_text())["stage_seconds"]
    out.update({f"  control stage {k}": v for k, v in stages.items()})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    rows: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as d:
        one_demo(Path(d) / "warm")  # not counted: page cache, numba cache
        for k in range(args.runs):
            for name, seconds in one_demo(Path(d) / f"run{k}").items():
                rows.setdefault(name, []).append(seconds)
    print(f"examples/demo.sh, {args.runs} runs (seconds): median, min, max")
    for name, values in rows.items():
        print(f"  {name:<28} {statistics.median(values):7.3f}  {min(values):7.3f}  {max(values):7.3f}")


if __name__ == "__main__":
    main()
