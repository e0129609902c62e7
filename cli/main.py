"""The ``msc`` command: ``msc reconstruct``, ``msc control``, ``msc export``, ``msc replay``,
``msc plan draft``, ``msc warmup``."""

from __future__ import annotations

import os
import signal
import sys

#: Signals that stop a run cleanly (exit 128 + the number: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP).
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _stop_while_starting(signum, frame) -> None:  # noqa: ARG001
    """A stop signal while the console script is still importing (nothing is written yet): say so and
    exit 128 + the number at once, instead of Python's KeyboardInterrupt traceback."""
    try:
        os.write(2, f"error: interrupted by {signal.Signals(signum).name} while msc was starting; nothing was "
                    "written\n".encode())
    except OSError:
        pass
    os._exit(128 + signum)


if os.path.basename(sys.argv[0] if sys.argv else "") == "msc":  # the console script, not an importing test
    for _name in STOP_SIGNALS:
        try:
            signal.signal(getattr(signal, _name), _stop_while_starting)
        except (AttributeError, OSError, ValueError):
            pass

from typing import Annotated  # noqa: E402

import typer  # noqa: E402

from msc.pipeline import __version__

app = typer.Typer(
    name="msc",
    help="Motion and shape control of soft robots: from photos and a motion plan to an air-pressure schedule.\n\n"
    "Example: msc reconstruct sample_images/pneunet --length 0.112 --out run/shapes.json; "
    "msc plan draft run/shapes.json --out run/plan.yaml; msc control run/plan.yaml --out run/; "
    "msc export run/ --rate 500; msc replay run/run.mcap\n\n"
    "Exit codes: 0 done, 1 bad input, 2 usage error, 3 numerical failure, 4 internal error (a bug).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"msc {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", "-V", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """msc: motion and shape control of soft robots (Eldeeb, Zhang & Shabana, Nonlinear Dyn. 2021)."""


from . import calibrate, control, export, plan, reconstruct, replay, sweep, warmup  # noqa: E402  (each registers its command)

#: BLAS libraries whose thread count msc pins to one (unless the user set it): msc's dense systems are
#: small (48-400 unknowns per sample), where two OpenBLAS threads fight each other and the compiled
#: kernels' own threads (one competing process doubled a wall time); the large systems are banded
#: and solved in the compiled loops.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


#: The stop signal received, if any, and whether its Interrupted was raised (the exception may reach run()
#: as another one: a compiled extension being imported turns it into an ImportError).
STOPPED: dict = {"signum": None, "raised": False}
#: Python code that C calls back into (numba's compiler, through llvmlite's object cache): an exception
#: raised there is swallowed by ctypes, so the Interrupted is raised a little later, once out of it.
CALLBACK_PACKAGES = (f"{os.sep}llvmlite{os.sep}", f"{os.sep}ctypes{os.sep}")
RETRY_S = 0.02


def _in_callback(frame) -> bool:
    while frame is not None:
        if any(p in frame.f_code.co_filename for p in CALLBACK_PACKAGES):
            return True
        frame = frame.f_back
    return False


def _stop_on_signals() -> None:
    """Turn SIGINT, SIGTERM and SIGHUP into ``Interrupted`` in the main thread (between two Python steps:
    the compiled loops return at least every ~0.2 s of work), so that logs are closed and partial outputs
    filed away on the way out. Inside a callback from C (numba compiling a kernel) the exception would be
    lost: it is raised RETRY_S later instead (SIGALRM), as it is when Python drops it (an exception in a
    weakref callback or a __del__ goes to sys.unraisablehook). A second signal during the clean-up ends the
    process at once."""
    from msc.pipeline.errors import Interrupted

    def deliver(frame) -> None:
        if _in_callback(frame):
            signal.setitimer(signal.ITIMER_REAL, RETRY_S)
            return
        STOPPED["raised"] = True
        raise Interrupted(STOPPED["signum"], signal.Signals(STOPPED["signum"]).name)

    def handler(signum, frame):
        if STOPPED["signum"] is not None:
            os._exit(128 + signum)
        STOPPED["signum"] = signum
        deliver(frame)

    def retry(signum, frame):  # noqa: ARG001
        if STOPPED["signum"] is not None and not STOPPED["raised"]:
            deliver(frame)

    for name in STOP_SIGNALS:
        if hasattr(signal, name):
            try:
                signal.signal(getattr(signal, name), handler)
            except (OSError, ValueError):  # not the main thread, or a signal this platform refuses
                pass
    if hasattr(signal, "SIGALRM") and hasattr(signal, "setitimer"):
        signal.signal(signal.SIGALRM, retry)
        python_hook = sys.unraisablehook

        def unraisable(info) -> None:
            # raised where Python drops exceptions (a weakref callback, such as the one of importlib's
            # module locks, a __del__): printed as "Exception ignored" and the command ran on to exit 0
            if isinstance(info.exc_value, Interrupted) and STOPPED["raised"]:
                STOPPED["raised"] = False
                signal.setitimer(signal.ITIMER_REAL, RETRY_S)
                return
            python_hook(info)

        sys.unraisablehook = unraisable


def run() -> None:
    """The ``msc`` console script: the typer app with one BLAS thread, and a fast exit.

    Every command closes its logs and output files before it returns, so after flushing stdout and
    stderr the process ends with os._exit: the interpreter's teardown of numba, scipy and rerun took
    0.2-0.5 s per run and does nothing msc needs. An exception that no command turned into a message
    is a bug: one line naming a file with its traceback, and exit 4 (with -v, the traceback on stderr too).
    """
    from msc.pipeline.errors import Interrupted

    from .console import EXIT_INPUT, EXIT_INTERNAL, OUT_OF_MEMORY

    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    _stop_on_signals()
    code = 0
    try:
        app()
    except Interrupted as exc:
        code = _stopped(exc)
    except SystemExit as exc:
        if exc.code is None:
            code = 0
        elif isinstance(exc.code, int):
            code = exc.code
        else:  # sys.exit("message"): print it as Python would
            print(exc.code, file=sys.stderr)
            code = 1
    except MemoryError:  # a resource limit, not a bug: the run asked for more than this machine has
        print(f"error: {OUT_OF_MEMORY}", file=sys.stderr)
        code = EXIT_INPUT
    except Exception as exc:  # noqa: BLE001  (a bug: one line here, the traceback in a file)
        if STOPPED["signum"] is not None:  # the stop signal, surfacing as another exception
            code = _stopped(Interrupted(STOPPED["signum"], signal.Signals(STOPPED["signum"]).name))
        else:
            code = EXIT_INTERNAL
            _report_bug(exc)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more can be said
            pass
    os._exit(code)


def _stopped(exc) -> int:
    """The one line of a run stopped by a signal (an ``Interrupted``); returns its exit code."""
    print(f"error: {exc}: the run stopped; its logs are closed, and an earlier run in the same folder is untouched",
          file=sys.stderr)
    return exc.exit_code


def _report_bug(exc: BaseException) -> None:
    """The one-line message of an internal error, and its traceback in a file: ``traceback.txt`` in the
    failed-<time>/ folder a command filed its staged run in (``console.CRASH``), else a file in the
    temporary folder. With -v the traceback is printed too."""
    import tempfile
    import time
    import traceback

    from .console import CRASH, VERBOSE

    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    if VERBOSE["on"]:
        print(text, end="", file=sys.stderr)
    folder = CRASH.get("folder")
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    path = os.path.join(folder, "traceback.txt") if folder else os.path.join(
        tempfile.gettempdir(), f"msc-traceback-{stamp}-{os.getpid()}.txt")
    try:
        with open(path, "w", encoding="utf-8") as f:
            f.write(f"msc {__version__}, Python {sys.version.split()[0]}, {stamp}\n")
            f.write("command: " + " ".join(sys.argv) + "\n\n" + text)
        where = f"its traceback is in {path}"
    except OSError as write_error:
        where = f"its traceback could not be written ({write_error.strerror or write_error}); rerun with -v to see it"
    what = " ".join(f"{type(exc).__name__}: {exc}".split())
    if len(what) > 300:
        what = what[:297] + "..."
    print(f"error: internal error ({what}); this is a bug in msc {__version__}: please report it with the command; "
          f"{where}", file=sys.stderr)


__all__ = ["app", "calibrate", "control", "export", "plan", "reconstruct", "replay", "run", "sweep", "warmup"]
