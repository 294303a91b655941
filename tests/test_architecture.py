"""The folder layout is the data flow (sensors -> energy state -> model -> planner -> commands), and
the paper's method stands alone: no module of the paper path imports a diagnostic study
(``eed.studies``), an option beyond the paper (``eed.options``), the viewer (``viz``) or the hardware
layer (``hardware``), not even inside a function. The command-line entry points (``cli*.py``) are
where those are plugged in, so they are not part of the path."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_PATH = ("eed/*.py", "eed/gait/*.py", "eed/model/*.py", "eed/planner/*.py", "eed/sim/*.py",
              "eed/learning/*.py")
FORBIDDEN = ("eed.studies", "eed.options", "viz", "hardware")


def paper_modules() -> list[Path]:
    files = {p for pattern in PAPER_PATH for p in ROOT.glob(pattern)}
    return sorted(p for p in files if not p.name.startswith("cli"))


def imported(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` in ``path`` names (absolute imports)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def forbidden(names: set[str]) -> list[str]:
    return sorted(n for n in names if any(n == f or n.startswith(f + ".") for f in FORBIDDEN))


def test_the_paper_path_is_found():
    names = {p.relative_to(ROOT).as_posix() for p in paper_modules()}
    assert {"eed/learning/agent.py", "eed/learning/mbrl.py", "eed/gait/problem.py",
            "eed/planner/pmpc.py", "eed/model/lgmff.py", "eed/energy.py"} <= names
    assert not any(n.startswith(("eed/studies", "eed/options")) or "/cli" in n for n in names)


@pytest.mark.parametrize("path", paper_modules(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_paper_path_imports_no_study_option_viewer_or_hardware(path):
    assert forbidden(imported(path)) == []


def test_the_scan_sees_imports_inside_functions(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from eed.options import controls\n    import viz.live\n"
                     "from eed.studies.oracle import x\nfrom eed import energy\n")
    assert forbidden(imported(probe)) == ["eed.options", "eed.options.controls", "eed.studies.oracle",
                                          "eed.studies.oracle.x", "viz.live"]
