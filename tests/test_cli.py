"""The command line's own checks: what it prints for --version and how it refuses bad options."""

import subprocess
import sys

import pytest

import jaxcell
from jaxcell.cli import main


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxcell {jaxcell.__version__}"


@pytest.mark.parametrize("option, value", [("--steps", "0"), ("--steps", "-3"), ("--refinement", "0")])
def test_demo_refuses_a_count_below_one_in_one_line(option, value):
    """A zero or negative step count once printed an empty table; now it is a usage error
    (exit 2) naming the option and the valid range, before anything is computed."""
    run = subprocess.run([sys.executable, "-m", "jaxcell.cli", "demo", option, value], capture_output=True, text=True)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and option.lstrip("-") in lines[0] and ">= 1" in lines[0], run.stderr
    assert run.stdout == ""


@pytest.mark.parametrize("command", [
    ["indent", "--out", "{missing}/force.csv"],
    ["aspirate", "--plot", "{missing}/aspiration.png"],
    ["demo", "--out", "{missing}/demo.csv"],
    ["sweep", "indentation", "--store", "{missing}/sweep.sqlite"],
    ["diagnose", "data.csv", "--report", "{missing}/report"],
])
def test_an_output_in_a_missing_folder_is_refused_before_anything_is_computed(command, tmp_path, capsys, monkeypatch):
    """The command's output paths are checked first: the command itself never runs, and the
    error is one line naming the option and the missing folder (exit 2)."""
    import jaxcell.cli as cli

    missing = tmp_path / "no-such-folder"
    argv = [a.format(missing=missing) for a in command]
    args = cli.build_parser().parse_args(argv)

    def ran(_):
        raise AssertionError("the command ran before its outputs were checked")

    monkeypatch.setattr(args, "func", ran)
    monkeypatch.setattr(cli.build_parser().__class__, "parse_args", lambda self, a=None: args)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and "does not exist" in err[0], err


def test_demo_labels_its_hertz_column_as_a_reference_not_an_error(capsys):
    """The demo's force runs above the small-strain Hertz column by design (tension, large
    strain); the table carries their ratio and says why."""
    assert main(["demo", "--steps", "2", "--refinement", "1"]) == 0
    out = capsys.readouterr().out
    assert "force/Hertz" in out and "tension" in out and "large" in out
