"""The repository keeps its promises: CI runs exactly the README's test command, and the CLI answers."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_command(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(rf"<!-- {marker} -->\s*```bash\n(.+?)\n```", text)
    assert match, f"README.md has no command after <!-- {marker} -->"
    return match.group(1).strip()


def test_ci_runs_exactly_the_readme_test_command():
    ci_lines = [line.strip() for line in (ROOT / ".ci/run").read_text().splitlines()]
    assert _readme_command("msc-test") in ci_lines


def test_main_command_script_exists():
    command = _readme_command("msc-main")
    script = re.search(r"bash (\S+)", command).group(1)
    assert (ROOT / script).is_file()


def test_version_and_help():
    from typer.testing import CliRunner

    from msc.cli.main import app
    from msc.pipeline import __version__

    runner = CliRunner()
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("reconstruct", "control", "replay"):
        assert command in result.output


def test_console_script_installed():
    exe = Path(sys.executable).parent / "msc"
    assert exe.exists(), "the msc console script is not installed next to this Python"
    out = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "msc" in out.stdout
