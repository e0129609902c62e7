"""The figures the README quotes, computed rather than typed (README "What the demo gives" and "The paper's
examples, both pressure methods").

    .venv/bin/python examples/readme_figures.py [--demo RUN] [--write README.md]

--demo RUN: a run folder of examples/demo.sh (default runs/demo; run the demo first). The script runs
what else it needs into runs/readme/: the demo's photos with the paper's projection instead of the fit,
and the paper's four examples with both methods (the fit needs keyframes: the planned motion's states
at t = 0, T/2 and T, taken from the projection run). Prints the tables as markdown; --write replaces
the blocks between `<!-- figures:NAME -->` and `<!-- /figures:NAME -->` in the README.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MSC = str(Path(sys.executable).parent / "msc")
WORK = ROOT / "runs" / "readme"


def msc(*args: str) -> None:
    subprocess.run([MSC, *args, "--no-log", "-q"], check=True, stderr=subprocess.DEVNULL)


def summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def demo_block(demo: Path) -> str:
    """Recovered against true pressure at the photos, and the two methods on the same photos."""
    truth = json.loads((ROOT / "sample_images" / "pneunet_ramp" / "pressure_truth.json").read_text())
    fit = summary(demo)
    project_dir = WORK / "demo_project"
    project_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(demo / "shapes.json", project_dir / "shapes.json")
    plan = (demo / "plan.yaml").read_text().replace("pressure:\n", "pressure:\n  method: project\n", 1)
    (project_dir / "plan.yaml").write_text(plan)
    msc("control", str(project_dir / "plan.yaml"), "--out", str(project_dir))
    project = summary(project_dir)
    peak = max(f["pressures_pa"][0] for f in truth["frames"])
    lines = ["| photo | t (s) | true (kPa) | recovered (kPa) | off (% of peak) |", "|---|---|---|---|---|"]
    for k, (f, t) in enumerate(zip(fit["keyframe_fit"], truth["frames"])):
        p, sd, true = f["pressures_pa"][0], f.get("pressure_std_pa", [float("nan")])[0], t["pressures_pa"][0]
        lines.append(f"| {k} | {f['time_s']:g} | {true / 1e3:.1f} | {p / 1e3:.1f} ± {sd / 1e3:.1f} | "
                     f"{100 * (p - true) / peak:+.2f} |")
    L = fit.get("length_m", 0.112)
    lines += ["", "| on the demo's photos | fit (default) | projection (paper Eq. 26-31) |", "|---|---|---|"]
    rows = [
        ("peak pressure (kPa)", lambda s: f"{s['max_pressure_pa'] / 1e3:.0f}"),
        ("worst photo: body driven by the pressure alone vs photo (mm)", lambda s: f"{1e3 * s['keyframe_error_m']:.2f}"),
        ("worst node vs the plan over the motion (mm, % of L)",
         lambda s: f"{1e3 * s['pressure_tracking_error_m']:.2f} ({100 * s['pressure_tracking_error_m'] / L:.2f} %)"),
    ]
    for label, cell in rows:
        lines.append(f"| {label} | {cell(fit)} | {cell(project)} |")
    return "\n".join(lines)


def paper_block() -> str:
    """The four examples with the projection (as the paper) and with the fit (keyframes at 0, T/2, T)."""
    lines = ["| example | projection: peak (MPa) | unexplained share | pressure-only error (% of L) | "
             "fit: peak (MPa) | pressure-only error (% of L) | fit's verdict |", "|---|---|---|---|---|---|---|"]
    for k in range(1, 5):
        plan_path = ROOT / "examples" / "paper" / f"example{k}.yaml"
        run = WORK / f"example{k}"
        text = plan_path.read_text().replace("output: {sample_interval_s: 1.0e-5}",
                                             "output: {sample_interval_s: 1.0e-4}")
        run.mkdir(parents=True, exist_ok=True)
        (run / "plan.yaml").write_text(text)
        msc("control", str(run / "plan.yaml"), "--out", str(run / "project"))
        s_proj = summary(run / "project")
        # keyframes for the fit: the planned states at 0, T/2, T (from the projection run's inverse dynamics)
        data = np.load(run / "project" / "timeseries.npz")
        t, q = data["times_s"], data["q"]
        pick = [0, len(t) // 2, len(t) - 1]
        L = s_proj.get("length_m", 0.5)
        n_el = s_proj["n_elements"]
        doc = {"schema": "msc.shapes/1", "units": {"length": "m", "time": "s", "gradients": "1"},
               "mesh": {"n_elements": n_el, "length_m": L, "height_m": 0.2, "width_m": 0.015},
               "coordinate_order": ["x", "y", "r_x1", "r_x2", "r_y1", "r_y2"], "method": "planned motion",
               "frames": [{"time_s": float(t[i]), "nodes": q[i].reshape(-1, 6).tolist(), "rms_residual_m": 0.0,
                           "max_residual_m": 0.0} for i in pick]}
        (run / "keyframes.json").write_text(json.dumps(doc))
        fit_text = re.sub(r"motion:\n(  .*\n)+", "motion:\n  keyframes: {shapes: keyframes.json}\n", text)
        fit_text = fit_text.replace("pressure:\n", "pressure:\n  method: fit\n", 1)
        (run / "plan_fit.yaml").write_text(fit_text)
        msc("control", str(run / "plan_fit.yaml"), "--out", str(run / "fit"))
        s_fit = summary(run / "fit")
        bad = s_fit.get("unreachable_keyframes") or []
        shortening = [float(x) for f in s_fit["keyframe_fit"] if f["frame"] in bad
                      for x in re.findall(r"([0-9.]+) % shorter", f["note"])]
        verdict = "every keyframe reachable" if not bad else (
            f"{len(bad)} of {len(s_fit['keyframe_fit'])} keyframes unreachable" +
            (f": the centreline must shorten by up to {max(shortening):.1f} %" if shortening else ""))
        lines.append(
            f"| {k} | {s_proj['max_pressure_pa'] / 1e6:.1f} | {100 * s_proj['pressure_residual']:.0f} % | "
            f"{100 * s_proj['pressure_tracking_error_m'] / L:.1f} | {s_fit['max_pressure_pa'] / 1e6:.2f} | "
            f"{100 * s_fit['pressure_tracking_error_m'] / L:.1f} | {verdict} |")
    return "\n".join(lines)


def replace_block(text: str, name: str, body: str) -> str:
    start, end = f"<!-- figures:{name} -->", f"<!-- /figures:{name} -->"
    if start not in text or end not in text:
        raise SystemExit(f"README has no block {start} ... {end}")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{body}\n{end}{tail}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", type=Path, default=ROOT / "runs" / "demo")
    ap.add_argument("--write", type=Path, default=None)
    args = ap.parse_args()
    if not (args.demo / "summary.json").is_file():
        raise SystemExit(f"{args.demo}: no demo run; run `bash examples/demo.sh {args.demo}` first")
    blocks = {"demo": demo_block(args.demo), "paper": paper_block()}
    for name, body in blocks.items():
        print(f"<!-- figures:{name} -->\n{body}\n")
    if args.write is not None:
        text = args.write.read_text()
        for name, body in blocks.items():
            text = replace_block(text, name, body)
        args.write.write_text(text)


if __name__ == "__main__":
    main()
