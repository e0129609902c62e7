"""Run the stages a plan names and write the results into a run folder (`msc control`).

Stages: model, trajectory, inverse, forward (if solver.forward_check), pressure (if the plan has a
pressure section), outputs. ``progress(stage, fraction)`` is called on long stages.
Files (all written atomically): summary.json, timeseries.npz, actuation.csv, nodes.csv, *.png.
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, atomic
from .ancf import Material, body_outline, build_model
from .errors import ConvergenceError, InputError
from .integrate.static import stress_free_reference
from .artifacts import ActuationForces
from .export import clean_numbers
from .dynamics import (
    InverseOptions,
    TrackingReport,
    constraint_violations,
    forward_check,
    free_equation_residual,
    inverse_dynamics,
)
from .plan import Plan, figure_format, memory_problem
from .record import NULL_RECORDER, at_output_samples
from .trajectory import (COMPONENT_NAMES, build_constraints, build_mesh, check_supports_allow, plan_gravity,
                         support_dofs_of)

Progress = Callable[[str, float], None]

UNITS = {
    "time": "s", "position": "m", "gradient": "dimensionless (dr/dx)", "force_position_dof": "N",
    "force_gradient_dof": "N m", "pressure": "Pa", "stage_seconds": "s",
}
FORCE_UNITS = ("N", "N", "N_m", "N_m", "N_m", "N_m")
FORCE_NAMES = ("F_x", "F_y", "F_rx1", "F_rx2", "F_ry1", "F_ry2")


@dataclass(frozen=True)
class RunResult:
    out_dir: Path
    summary: dict
    actuation: ActuationForces
    tracking: TrackingReport | None
    files: tuple[str, ...] = field(default=())
    extras: dict = field(default_factory=dict)  # e.g. the PressureResult


#: Rows formatted per piece of a CSV output (a few MB of text: each piece is quick, a stop signal waits
#: for one piece at most; a 600 000-sample nodes.csv as one string took seconds to encode and write).
CSV_ROWS_PER_PIECE = 20_000


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    """rows (n, n_columns) under a header line, written atomically piece by piece."""
    def write(f) -> None:
        head = io.StringIO()
        csv.writer(head, lineterminator="\n").writerow(header)
        f.write(head.getvalue().encode("utf-8"))
        for start in range(0, len(rows), CSV_ROWS_PER_PIECE):
            piece = io.StringIO()
            np.savetxt(piece, rows[start:start + CSV_ROWS_PER_PIECE], fmt="%.10g", delimiter=",")
            f.write(piece.getvalue().encode("utf-8"))

    atomic.write_with(path, write)


def sample_times(duration_s: float, interval_s: float) -> np.ndarray:
    n = int(round(duration_s / interval_s))
    if abs(n * interval_s - duration_s) > 1e-9 * duration_s:
        n = int(np.ceil(duration_s / interval_s))
    return np.linspace(0.0, duration_s, n + 1)


def run_plan(plan: Plan, out_dir, recorder=NULL_RECORDER, progress: Progress | None = None,
             figures: str | None = None, provenance: dict | None = None, figure_process=None) -> RunResult:
    """Build the body, the constraints, solve the inverse dynamics, check forward, write the outputs.

    figures: "png", "svg", "pdf" or "none" (default: plan.output.figures, or none when plan.output.plots
    is false). provenance: ``pipeline.record_files.provenance(...)`` records of this run (run id, plan
    and input hashes; the logs' own when the recorder came from ``open_recorders``), for summary.json
    and pressure.json; made here from the plan's inputs when neither gives them. figure_process: a
    ``figure_process.FigureProcess`` that draws the figures beside the rest of the run: run_plan
    returns when it has handed them all over, and the caller waits for them with
    ``figure_process.wait()`` (msc control: after closing the logs, before filing the run folder).
    """
    out_dir = Path(out_dir)
    figures = figure_format(plan, figures)
    if figures == "none":
        figure_process = None
    if figure_process is not None:
        from .figures import background
    else:
        background = nullcontext
    out_dir.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}

    def stage(name, log=True):  # log=False: the stage function marks its own start and end
        class _Timed:
            def __enter__(self_inner):
                self_inner.cm = recorder.stage(name) if log else nullcontext()
                self_inner.cm.__enter__()
                self_inner.t0 = time.perf_counter()
                if progress:
                    progress(name, 0.0)

            def __exit__(self_inner, *exc):
                seconds[name] = time.perf_counter() - self_inner.t0
                if progress and exc[0] is None:
                    progress(name, 1.0)
                return self_inner.cm.__exit__(*exc)

        return _Timed()

    def fraction(name, total):  # inside a stage: 1.0 is left to the stage's end
        return None if progress is None else (lambda t: progress(name, min(0.999, t / total)))

    inner_progress = None if progress is None else (lambda name, f: progress(name, min(0.999, f)))

    # --- model -----------------------------------------------------------------------------------
    with stage("model"):
        mesh = build_mesh(plan)
        material = Material(**plan.body.material.model_dump())
        gravity, gravity_note = plan_gravity(plan)
        supports = support_dofs_of(plan)
        reference_note = "the rest geometry as given"
        if plan.sagged_reference:  # the rest photo sags under gravity: solve for the stress-free shape
            photo = mesh.reference
            try:
                mesh, iterations, misfit = stress_free_reference(mesh, material, gravity, supports, photo)
            except ConvergenceError as exc:
                raise ConvergenceError(
                    f"the stress-free shape of the rest photo (reference.sagged_by_gravity) could not be computed: "
                    f"{exc}. The body as described cannot hold the photographed shape under its own weight: check "
                    "body.height_m, body.width_m and material.youngs_modulus_pa, or set reference.sagged_by_gravity: "
                    "false if the photo shows the unloaded body") from None
            sag = float(np.abs((photo - mesh.reference).reshape(-1, 6)[:, :2]).max())
            reference_note = (f"stress-free shape computed from the rest photo taken under gravity: it sags "
                              f"{1e3 * sag:.3g} mm into the photo ({iterations} iterations, misfit {misfit:.2g} m)")
        model = build_model(mesh, material, gravity_m_s2=gravity)
        recorder.values("model/settings", {
            "n_elements": mesh.n_elements, "n_dof": mesh.n_dof, "length_m": mesh.length_m,
            "height_m": mesh.height_m, "width_m": mesh.width_m, "law": material.law,
            "poisson_split": material.poisson_split, "gravity": plan.body.gravity, "reference": reference_note,
            "gravity_m_s2": list(gravity), "gravity_direction_from": gravity_note,
        })
        recorder.lines("model/reference_outline", [body_outline(mesh, mesh.reference)], time_s=0.0)
    options = InverseOptions(time_step_s=plan.solver.time_step_s, rho_inf=plan.solver.rho_inf,
                             newton_tolerance=plan.solver.newton_tolerance)

    # --- trajectory ------------------------------------------------------------------------------
    with stage("trajectory"):
        constraints = build_constraints(plan, mesh)
        T = float(constraints.duration_s)
        if plan.output.sample_interval_s > T or plan.solver.time_step_s > T:
            raise InputError(f"the motion lasts {T:g} s ({constraints.description}), shorter than "
                             "output.sample_interval_s or solver.time_step_s; shorten them")
        check_supports_allow(plan, mesh, constraints)
        too_big = memory_problem(plan, T)  # the plan alone may not know T (keyframe times from the photos)
        if too_big:
            raise InputError(f"output.sample_interval_s: {too_big}")
        times = sample_times(T, plan.output.sample_interval_s)
        f = constraints.evaluate(times)[0]
        recorder.series("trajectory/constraints", times, f, list(constraints.labels))
        recorder.text("trajectory/description", constraints.description)

    # --- inverse ---------------------------------------------------------------------------------
    with stage("inverse"):
        actuation = inverse_dynamics(model, constraints, supports, times, options, recorder, fraction("inverse", T))
        violations = constraint_violations(actuation, constraints)
        free_res = free_equation_residual(model, actuation)
        _log_inverse(recorder, mesh, actuation, violations)

    # --- forward ---------------------------------------------------------------------------------
    tracking = None
    forward_message = ""
    if plan.solver.forward_check:
        with stage("forward"):
            f_opts = InverseOptions(
                time_step_s=plan.solver.forward_time_step_s or plan.solver.time_step_s,
                rho_inf=plan.solver.rho_inf, newton_tolerance=plan.solver.newton_tolerance,
            )
            # Q_ca(t) must be known at every forward step: if the steps are not output samples,
            # solve the inverse problem on the step grid too (linear interpolation would bias the check).
            n_fwd = max(1, int(np.ceil(T / f_opts.time_step_s - 1e-9)))
            grid = np.linspace(0.0, T, n_fwd + 1)
            # shifted by the tolerance: a grid time one ulp above its sample must find that sample
            k = np.searchsorted(times, grid - 1e-12 * T).clip(0, len(times) - 1)
            on_samples = np.all(np.abs(times[k] - grid) <= 1e-12 * T)
            source = actuation if on_samples else inverse_dynamics(model, constraints, supports, grid, options)
            try:
                tracking = forward_check(model, source, supports, f_opts, recorder, fraction("forward", T))
            except ConvergenceError as exc:
                # an open-loop check of a plan whose prescribed shapes fight the body (noisy photographed
                # stretch or thickness) can diverge: that is a finding about the plan, not a failed run
                forward_message = (f"the forward check with the generalized forces diverged: {exc}. The open-loop "
                                   "actuation forces do not hold this motion (see docs/control.md)")
                recorder.text("forward/check", forward_message, level="warning")
            else:
                nodes = [f"node{n + 1}" for n in range(mesh.n_nodes)]
                recorder.series("forward/tracking_error_m",
                                *at_output_samples(times, tracking.times_s, tracking.position_error_m), nodes)
                recorder.series("forward/gradient_error",
                                *at_output_samples(times, tracking.times_s, tracking.gradient_error), nodes)

    figure_files = None
    if figure_process is not None:  # the run's figures need only the motion: drawn beside the pressure stage
        with background(figure_process):
            figure_files = _write_figures(out_dir, mesh, actuation, tracking, figures)

    run_info = _run_info(plan, out_dir, recorder, provenance)
    summary: dict[str, Any] = {
        **run_info,
        "plan": plan.motion.model_dump(mode="json"),
        "n_elements": mesh.n_elements,
        "n_dof": mesh.n_dof,
        "n_constraints": int(constraints.n_constraints),
        "n_supports": int(len(supports)),
        "fully_constrained": bool(actuation.fully_constrained),
        "n_samples": int(len(times)),
        "sample_interval_s": float(times[1] - times[0]),
        "duration_s": T,
        "reference": reference_note,
        "keyframe_times_source": None if constraints.keyframes is None else constraints.keyframes.time_source,
        "constitutive_law": material.law,
        "poisson_split": material.poisson_split,
        "gravity": plan.body.gravity,
        "gravity_m_s2": list(gravity),
        "gravity_direction_from": gravity_note,
        "constraint_residual": float(actuation.constraint_residual),
        "constraint_violations": violations,
        "free_equation_residual": free_res,
        "max_tracking_error_m": None if tracking is None else tracking.max_tracking_error_m,
        "max_gradient_error": None if tracking is None else tracking.max_gradient_error,
        "max_tracking_error_rel_length": None if tracking is None else tracking.max_tracking_error_m / mesh.length_m,
        "forward_message": forward_message,
        "max_actuation_position_dof_n": float(np.abs(actuation.actuation.reshape(len(times), -1, 6)[..., :2]).max()),
        "max_actuation_gradient_dof_n_m": float(np.abs(actuation.actuation.reshape(len(times), -1, 6)[..., 2:]).max()),
        "units": UNITS,
    }

    # --- pressure (optional, pipeline/pressure.py) -------------------------------------------------
    extras = {}
    if plan.pressure is not None:
        with stage("pressure", log=False):
            from msc.pipeline.pressure import pressure_stage, write_pressure_outputs

            pressure = pressure_stage(
                model, supports, actuation, plan.pressure, recorder, inner_progress,
                forward_dt_s=plan.solver.forward_time_step_s or plan.solver.time_step_s, rho_inf=plan.solver.rho_inf,
                method=plan.pressure_method, keyframes=constraints.keyframes,
            )
            with background(figure_process):
                summary.update(write_pressure_outputs(pressure, out_dir, figures=figures, provenance=run_info))
            extras["pressure"] = pressure

    # --- outputs ---------------------------------------------------------------------------------
    with stage("outputs"):
        files = _write_outputs(plan, out_dir, mesh, actuation, tracking, figures, figure_files)
    summary["stage_seconds"] = {k: round(v, 6) for k, v in seconds.items()}
    summary = clean_numbers(summary)
    atomic.write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    recorder.values("run/summary", {k: v for k, v in summary.items() if not isinstance(v, dict)})
    return RunResult(out_dir, summary, actuation, tracking, ("summary.json",) + files, extras)


SUMMARY_SCHEMA = "msc.summary/1"


def _run_info(plan: Plan, out_dir: Path, recorder, provenance: dict | None) -> dict:
    """summary.json's provenance keys: schema, msc version, run id, plan path and sha256, inputs."""
    from .plan import plan_inputs
    from .record_files import provenance as make_provenance

    info = provenance or getattr(recorder, "provenance", None)
    if info is None:
        info = make_provenance(None, [Path(p) for p in plan_inputs(plan).values() if Path(p).is_file()],
                               relative_to=out_dir)
    run = info.get("msc.run", {})
    out = {"schema": SUMMARY_SCHEMA, "msc_version": run.get("msc_version", __version__), "run_id": run.get("run_id"),
           "created_utc": run.get("created_utc")}
    out["plan_path"] = run.get("plan_path")
    out["plan_sha256"] = run.get("plan_sha256")
    out["inputs"] = dict(info.get("msc.inputs", {}))
    return out


def _log_inverse(recorder, mesh, actuation: ActuationForces, violations) -> None:
    t = actuation.times_s
    labels = [f"node{d // 6 + 1}.{COMPONENT_NAMES[d % 6]}" for d in actuation.constrained_dofs]
    recorder.series("inverse/multipliers", t, actuation.multipliers, labels)
    recorder.series("inverse/support_reactions", t, actuation.support_reactions,
                    [f"node{d // 6 + 1}.{COMPONENT_NAMES[d % 6]}" for d in actuation.support_dofs])
    recorder.series("inverse/actuation", t, actuation.actuation,
                    [f"node{d // 6 + 1}.{FORCE_NAMES[d % 6]}" for d in range(mesh.n_dof)])
    recorder.series("inverse/q", t, actuation.q, [f"node{d // 6 + 1}.{COMPONENT_NAMES[d % 6]}" for d in range(mesh.n_dof)])
    recorder.values("inverse/constraint_violations", violations)
    for k in np.unique(np.linspace(0, len(t) - 1, min(len(t), 51)).round().astype(int)):
        recorder.lines("inverse/shape", [body_outline(mesh, actuation.q[k])], time_s=float(t[k]))
        recorder.points("inverse/nodes", actuation.q[k].reshape(-1, 6)[:, :2], time_s=float(t[k]))


def _write_outputs(plan: Plan, out_dir: Path, mesh, actuation: ActuationForces, tracking, figures: str,
                   figure_files: list[str] | None = None) -> tuple[str, ...]:
    """timeseries.npz, the CSVs and the figures (``figure_files``: the names of those already handed to
    a figure process)."""
    t = actuation.times_s
    if figure_files is None:
        figure_files = _write_figures(out_dir, mesh, actuation, tracking, figures)
    files = []
    arrays = dict(
        times_s=t, q=actuation.q, qdot=actuation.qdot, qddot=actuation.qddot,
        constrained_dofs=actuation.constrained_dofs, support_dofs=actuation.support_dofs,
        multipliers=actuation.multipliers, support_reactions=actuation.support_reactions,
        actuation=actuation.actuation,
    )
    if tracking is not None:
        arrays.update(forward_times_s=tracking.times_s, forward_q=tracking.q,
                      forward_position_error_m=tracking.position_error_m, forward_gradient_error=tracking.gradient_error)
    # uncompressed (float noise compresses by 10-20 % and zlib took 0.1-1 s), streamed into the file in
    # numpy's 16 MB pieces rather than built in memory first
    atomic.write_with(out_dir / "timeseries.npz", lambda f: np.savez(f, **arrays))
    files.append("timeseries.npz")
    if plan.output.csv:
        free = np.setdiff1d(np.arange(mesh.n_dof), actuation.support_dofs)
        header = ["time_s"] + [f"node{d // 6 + 1}_{FORCE_NAMES[d % 6]}_{FORCE_UNITS[d % 6]}" for d in free]
        _write_csv(out_dir / "actuation.csv", header, np.column_stack([t, actuation.actuation[:, free]]))
        units = ("m", "m", "1", "1", "1", "1")
        header = ["time_s"] + [f"node{d // 6 + 1}_{COMPONENT_NAMES[d % 6]}_{units[d % 6]}" for d in range(mesh.n_dof)]
        _write_csv(out_dir / "nodes.csv", header, np.column_stack([t, actuation.q]))
        files += ["actuation.csv", "nodes.csv"]
    return tuple(files + figure_files)


def _write_figures(out_dir: Path, mesh, actuation: ActuationForces, tracking, figures: str) -> list[str]:
    if figures == "none":
        return []
    from . import figures as fg

    t = actuation.times_s
    ft = None if tracking is None else tracking.times_s
    fq = None if tracking is None else tracking.q
    node = min(5, mesh.n_nodes)
    with fg.FigureWriter(out_dir, figures) as writer:
        made = [
            writer.save(fg.node_displacements(mesh, t, actuation.q, ft, fq), "displacements"),
            writer.save(fg.gradient_norms("r_x", t, actuation.q, ft, fq), "norm_r_x"),
            writer.save(fg.gradient_norms("r_y", t, actuation.q, ft, fq), "norm_r_y"),
            writer.save(fg.final_shape(mesh, actuation.q[0], actuation.q[-1], None if fq is None else fq[-1]),
                        "final_shape"),
            writer.save(fg.node_forces(t, actuation.actuation, node), f"forces_node{node}"),
        ]
        if tracking is not None:
            made.append(writer.save(fg.tracking_error(tracking.times_s, tracking.position_error_m), "tracking_error"))
    return [f.name for f in made]
