"""`msc replay`: summarize an MCAP run log, export a channel to CSV, convert to .rrd."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from .main import app

_err = Console(stderr=True)


def _fail(message: str, code: int) -> None:
    _err.print(f"[red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def _fmt_s(t: float | None) -> str:
    return "-" if t is None else f"{t:.6g}"


@app.command("replay")
def replay(
    log: Annotated[Path, typer.Argument(help="A run's MCAP log, e.g. RUN/run.mcap.", show_default=False, metavar="LOG")],
    topic: Annotated[
        str | None, typer.Option("--topic", "-t", help="A channel to print or export, e.g. /pressure/channels.")
    ] = None,
    start: Annotated[float | None, typer.Option("--start", help="First simulation time to include, s.")] = None,
    end: Annotated[float | None, typer.Option("--end", help="Last simulation time to include, s.")] = None,
    csv: Annotated[
        Path | None, typer.Option("--csv", help="Write the --topic channel to this CSV (time_s + one column per channel).")
    ] = None,
    to_rrd: Annotated[Path | None, typer.Option("--to-rrd", help="Convert the whole log to a rerun .rrd file.")] = None,
) -> None:
    """Summarize a run log (stages, channels, message counts, time range), export a channel, or convert it.

    Examples:

      msc replay run/run.mcap

      msc replay run/run.mcap --topic /pressure/channels --start 0.5 --end 2 --csv p.csv

      msc replay run/run.mcap --to-rrd run/replay.rrd   (then: rerun run/replay.rrd)

    Exit codes: 0 done, 1 missing or unreadable log, 2 bad usage (unknown topic, --csv without --topic).
    """
    from pipeline import replay as rp

    if csv is not None and topic is None:
        _fail("--csv needs --topic (run `msc replay LOG` to list the topics)", 2)
    if start is not None and end is not None and end < start:
        _fail(f"--end {end} is before --start {start}", 2)
    try:
        run = rp.read_run(log)
        if not run.complete:
            _err.print(
                f"[yellow]warning:[/] {log} has no summary (the run was interrupted); showing the recovered chunks",
                highlight=False,
                soft_wrap=True,
            )
        if topic is not None:
            names, times, values = rp.series_table(run, topic, start, end)
            if csv is not None:
                rp.write_csv(csv, names, times, values)
                typer.echo(f"wrote {len(times)} samples x {len(names)} channels of {topic} to {csv}")
            else:
                typer.echo(",".join(["time_s", *names]))
                for t, row in zip(times.tolist(), values.tolist()):
                    typer.echo(",".join(repr(x) for x in [t, *row]))
        if to_rrd is not None:
            rp.to_rrd(run, to_rrd)
            typer.echo(f"wrote {to_rrd} (open it with: rerun {to_rrd})")
        if topic is None and to_rrd is None:
            _summary(run, rp)
    except rp.ReplayUsageError as exc:
        _fail(str(exc), 2)
    except rp.ReplayError as exc:
        _fail(str(exc), 1)
    except OSError as exc:
        _fail(f"{exc.filename or log}: {exc.strerror or exc}", 1)
    except (ValueError, KeyError, TypeError) as exc:  # an MCAP file that msc did not write
        _fail(f"{log}: not an msc run log ({exc.__class__.__name__}: {exc})", 1)


def _summary(run, rp) -> None:
    out = Console(soft_wrap=True)
    meta = run.metadata.get("msc.run", {})
    span = rp.time_range(run)
    out.print(f"[bold]{run.path}[/]  ({'complete' if run.complete else 'recovered, interrupted run'})", highlight=False)
    out.print(
        f"msc {meta.get('msc_version', '?')}, run {meta.get('run_id', '?')}, "
        f"plan {meta.get('plan_path', '-')} sha256 {meta.get('plan_sha256', '-')[:12]}, "
        f"{len(run.metadata.get('msc.inputs', {}))} input file(s), "
        f"simulation time {('-' if span is None else f'{span[0]:.6g} .. {span[1]:.6g} s')}",
        highlight=False,
    )
    stages = Table(title="Stages")
    for col in ("stage", "status", "wall s"):
        stages.add_column(col)
    for s in rp.stages(run):
        stages.add_row(s.name, s.status, _fmt_s(s.wall_s))
    out.print(stages)
    table = Table(title="Channels")
    for col in ("topic", "schema", "messages", "start s", "end s", "channels"):
        table.add_column(col, justify="right" if col in ("messages", "start s", "end s") else "left")
    for c in rp.channels(run):
        names = "" if not c.names else ", ".join(c.names[:4]) + (f" (+{len(c.names) - 4})" if len(c.names) > 4 else "")
        table.add_row(c.topic, c.schema, str(c.count), _fmt_s(c.start_s), _fmt_s(c.end_s), names)
    out.print(table)
