"""The ``eed`` command line: help, parameter listing, unknown commands."""

import json
import subprocess
import sys

from eed.cli import main


def test_help_lists_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("learn", "bench", "view", "diagnose", "reproduce", "hardware"):
        assert cmd in out


def test_unknown_command_fails(capsys):
    assert main(["walk-on-water"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_info_json_lists_parameters():
    out = subprocess.run([sys.executable, "-m", "eed.cli", "info", "--json"], capture_output=True,
                         text=True, check=True).stdout
    data = json.loads(out)
    masses = [r for r in data["RobotParams"] if r["name"] == "m"]
    assert masses and masses[0]["value"] == 11.25 and masses[0]["unit"] == "kg"


def test_eed_command_defaults_to_one_blas_thread_but_respects_the_user():
    import os
    import subprocess
    import sys

    code = "import eed.cli, os; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["1", "1"]
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["2", "1"]
