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
