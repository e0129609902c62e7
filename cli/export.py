"""`msc export RUN/ --rate HZ`: the run's pressure schedule for a rig (resampled, in its units and format)."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from .console import EXIT_INPUT, EXIT_USAGE, Quiet, Verbose, check_quiet_verbose, fail, pipe_safe, warn
from .main import app


class Units(str, Enum):
    kPa = "kPa"
    Pa = "Pa"
    psi = "psi"


class Format(str, Enum):
    csv = "csv"
    json = "json"
    sorotraj = "sorotraj"
    ros2 = "ros2"


def _positive(value: float | None, option: str, allow_zero: bool = True, maximum: float = math.inf) -> None:
    if value is None:
        return
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        fail(f"{option} must be a {'non-negative' if allow_zero else 'positive'} number, got {value:g}", EXIT_USAGE)
    if value > maximum:
        fail(f"{option} must be at most {maximum:g}, got {value:g}", EXIT_USAGE)


@app.command("export")
@pipe_safe
def export(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN/", help="A run folder written by msc control (pressure.csv, pressure.json).")],
    rate: Annotated[float, typer.Option("--rate", "-r", metavar="HZ", help="The controller's sample rate, Hz.")],
    units: Annotated[Optional[Units], typer.Option("--units", "-u", help="Pressure unit of the file (gauge); default kPa (ros2: Pa).")] = None,
    fmt: Annotated[Format, typer.Option("--format", "-f", help="csv, json, sorotraj (its YAML trajectory definition) or ros2 (a JointTrajectory message as YAML).")] = Format.csv,
    ramp_in: Annotated[float, typer.Option("--ramp-in", metavar="S", help="Start with a smooth ramp from 0 gauge to the schedule's first value over S seconds.")] = 0.0,
    hold: Annotated[float, typer.Option("--hold", metavar="S", help="Hold the last value for S seconds after the schedule.")] = 0.0,
    vent: Annotated[bool, typer.Option("--vent", help="End vented at 0 gauge: a ramp down over --ramp-in seconds (one sample without it).")] = False,
    max_rate: Annotated[Optional[float], typer.Option("--max-rate", metavar="PA_S", help="The rig's slew limit, Pa/s (default: the plan's pressure.max_rate_pa_s).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Output file (default: RUN/pressure_<rate>hz_<unit>.<ext>).")] = None,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Write a run's pressure schedule for a rig: resampled to its rate, in its unit and format.

    Gauge pressure in the chosen unit; the units, the rate and the end state in the header; warnings
    (on stderr and in the file) about slew rates beyond the rig's limit, time on a bound and vacuum.

    Examples:

      msc export run/ --rate 500                       (run/pressure_500hz_kpa.csv)

      msc export run/ --rate 100 --format sorotraj --units psi --ramp-in 0.5 --hold 2 --vent

      msc export run/ --rate 1000 --format ros2 --out run/trajectory.yaml

    Exit codes: 0 done, 1 bad input (no run folder, no or broken pressure.csv, an output that cannot be
    written), 2 usage (a bad rate, duration or option).
    """
    from msc.pipeline import export as ex

    check_quiet_verbose(quiet, verbose)
    _positive(rate, "--rate", allow_zero=False, maximum=ex.RATE_RANGE_HZ[1])
    if rate < ex.RATE_RANGE_HZ[0]:
        fail(f"--rate must be at least {ex.RATE_RANGE_HZ[0]:g} Hz, got {rate:g}", EXIT_USAGE)
    _positive(ramp_in, "--ramp-in", maximum=ex.MAX_EXTRA_S)
    _positive(hold, "--hold", maximum=ex.MAX_EXTRA_S)
    _positive(max_rate, "--max-rate", allow_zero=False, maximum=1e12)
    unit = (units.value if units is not None else ("Pa" if fmt is Format.ros2 else "kPa"))
    if fmt is Format.ros2 and unit != "Pa":
        fail(f"--units {unit}: ROS 2 messages are SI (REP 103), so --format ros2 writes Pa; leave --units out",
             EXIT_USAGE)
    target = out if out is not None else run_dir / ex.default_name(fmt.value, rate, unit)
    if fmt is Format.sorotraj and target.suffix != ".yaml":
        fail(f"--out {target}: sorotraj loads trajectory definitions named *.yaml; give a .yaml file", EXIT_USAGE)
    if target.is_dir():
        fail(f"--out {target}: is a folder; give a file name", EXIT_USAGE)
    try:
        schedule = ex.read_schedule(run_dir)
    except ex.ExportError as exc:
        fail(str(exc), EXIT_INPUT)
    try:
        result = ex.build_export(schedule, rate, ramp_in_s=ramp_in, hold_s=hold, vent=vent, max_rate_pa_s=max_rate)
    except ValueError as exc:
        fail(f"--rate {rate:g}: {exc}", EXIT_USAGE)
    if not target.parent.is_dir():
        fail(f"{target}: the folder {target.parent} does not exist; create it or give another --out", EXIT_INPUT)
    try:
        ex.write_export(result, target, fmt.value, unit)
    except OSError as exc:
        fail(f"{target}: cannot be written ({exc.strerror or exc}); give --out in a writable folder", EXIT_INPUT)
    for message in result.warnings:
        warn(message)
    if not quiet:
        typer.echo(f"wrote {target}: {len(result.times_s)} samples at {rate:g} Hz over {result.times_s[-1]:.6g} s, "
                   f"{', '.join(result.channels)} in {unit} gauge ({fmt.value})")
    if verbose:
        for line in ex.header_lines(result, unit):
            typer.echo(f"  {line}")
