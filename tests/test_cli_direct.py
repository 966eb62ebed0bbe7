"""``retarget run`` without the typer app (retarget/cli/direct.py): the same arguments as
typer's for every line it reads, typer's own handling for every other, a quick start."""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from retarget.cli import direct, run as run_mod

ROOT = Path(__file__).resolve().parents[1]


def typer_kwargs(args: list[str]):
    """What typer calls ``run`` with for ``retarget run ARGS`` (None: it did not call it)
    and its exit code."""
    seen = []

    @functools.wraps(run_mod.run)
    def capture(**kwargs):
        seen.append(kwargs)

    app = typer.Typer(add_completion=False)
    app.command("run")(capture)
    app.command("other")(lambda: None)  # two commands: `run` is a subcommand, as in the real app
    res = CliRunner().invoke(app, ["run", *args])
    return (seen[0] if seen else None), res.exit_code


READ = [
    ["job.toml"],
    ["job.toml", "--out", "o", "--workers", "2"],
    ["--workers=3", "job.toml", "--no-resume", "--strict"],
    ["job.toml", "--clips", "some clips/x.amc", "--scheduler", "tcp://h:8786", "--resume"],
    ["job.toml", "--workers", "2", "--workers", "4"],  # the last one counts
    ["--out=o", "--", "job.toml"],
    ["job.toml", "--workers", "-1"],  # read (run() itself refuses it, as through typer)
    ["job.toml", "--out", "--strict"],  # a value that looks like an option is still the value, as in click
    ["job.toml", "--scheduler="],
]
LEFT_TO_TYPER = [
    [], ["--help"], ["job.toml", "--help"], ["job.toml", "--bogus"], ["job.toml", "extra"],
    ["job.toml", "--workers", "x"], ["job.toml", "--workers"], ["job.toml", "--workers", "2.5"],
    ["job.toml", "--wor", "2"], ["job.toml", "--strict=yes"], ["job.toml", "-h"],
]


@pytest.mark.parametrize("args", READ, ids=" ".join)
def test_the_direct_path_reads_a_line_as_typer_does(args):
    expected, code = typer_kwargs(args)
    assert code == 0 and expected is not None
    assert direct.parse(run_mod.run, args) == expected


@pytest.mark.parametrize("args", LEFT_TO_TYPER, ids=lambda a: " ".join(a) or "(none)")
def test_help_and_mistakes_go_to_typer(args):
    assert direct.parse(run_mod.run, args) is None
    called, code = typer_kwargs(args)
    assert called is None and (code != 0 or "--help" in args)  # typer's help or its error


def test_every_run_option_is_read_directly():
    # An option with a setting the direct path leaves to typer would send every
    # `retarget run` through the typer app again (0.3 s more before the first clip).
    params = direct._params(run_mod.run)
    assert params is not None
    assert {p.name for p in params} == set(run_mod.run.__code__.co_varnames[:run_mod.run.__code__.co_argcount])


def test_unknown_settings_and_types_are_left_to_typer():
    def f(a: "Annotated[Path, typer.Argument(exists=True)]"):
        pass

    def g(n: "Annotated[list, typer.Option()]" = None):
        pass

    def h(flag: "Annotated[bool, typer.Option('--flag')]" = True):  # click would make --flag set False
        pass

    assert direct.parse(f, ["x"]) is None and direct.parse(g, []) is None and direct.parse(h, []) is None


def _cli(*args, code: str | None = None, cwd=None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", code, *args] if code else [sys.executable, "-m", "retarget.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=cwd)


SPY = r"""
import sys
import retarget.pipeline.runner as runner
inner, seen = runner.run_clip, []
def spy(*a, **k):
    seen.append(sorted(m for m in ("typer", "pydantic", "click", "matplotlib", "trimesh", "pyrender", "dask")
                       if m in sys.modules))
    return inner(*a, **k)
runner.run_clip = spy
sys.argv = ["retarget", *sys.argv[1:]]
from retarget.cli.main import main
try:
    main()
except SystemExit as e:
    print("loaded:", ",".join(seen[0]) if seen else "no clip", "exit:", e.code)
"""


def test_run_reaches_its_first_clip_without_typer_or_plot_libraries(tmp_path):
    job = ROOT / "pipelines" / "foot_skate.toml"  # the shipped feet job on the sample walk
    done = _cli("run", str(job), "--out", str(tmp_path / "out"), "--workers", "1", code=SPY)
    assert done.stdout.split() == ["loaded:", "exit:", "0"], done.stdout + done.stderr
    assert "1 clip: " in done.stderr and " 0 failed" in done.stderr
    assert (tmp_path / "out" / "90_01" / "90_01.amc").is_file()


def test_direct_errors_are_one_line_with_typer_codes(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[solver]\nmethod = 'newton'\n")
    done = _cli("run", str(bad), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "solver.method" in done.stderr, done.stderr
    done = _cli("run", str(bad), "--workers", "0")
    assert done.returncode == 2 and done.stderr.strip() == "error: --workers: must be >= 1, got 0"
    done = _cli("run", str(bad), "--bogus")  # typer's own message
    assert done.returncode == 2 and "No such option: --bogus" in done.stderr


def test_help_is_complete():
    done = _cli("--help")
    assert done.returncode == 0
    for command in ("inspect", "fk", "export", "run", "render"):
        assert f"  {command} " in done.stdout, done.stdout
    done = _cli("run", "--help")
    assert done.returncode == 0
    for option in ("--clips", "--out", "--workers", "--scheduler", "--resume / --no-resume", "--strict"):
        assert option in done.stdout, done.stdout
