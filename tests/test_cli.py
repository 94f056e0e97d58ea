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
