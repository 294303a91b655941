"""The tutorials under ``tutorials/`` are executed, read as notebooks and checked for outputs.

Every ``tutorials/[0-9][0-9]_*.py`` (jupytext percent format) is

* run as a plain script in a subprocess, in a temporary directory, with ``EED_FAST=1`` (shortened
  simulations) and ``MPLBACKEND=Agg``; a failure shows the script's stderr;
* required to write at least one PNG figure (under ``EED_FAST`` the figures go to the working
  directory, see ``tutorials/_figures.py``), a non-trivial one (> 5 kB);
* read by ``jupytext.read`` into a notebook with a markdown title cell, markdown and code cells,
  and no outputs, and its text must hold no stored outputs (``# Out[``, base64 image data);
* required to import the package (``import eed`` / ``from eed...``) and to define no function or
  class under the name of one the package already defines (tutorials import, they never copy).
"""

from __future__ import annotations

import ast
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS_DIR = ROOT / "tutorials"
TUTORIALS = sorted(TUTORIALS_DIR.glob("[0-9][0-9]_*.py"))
TIMEOUT_S = 120.0
"""Per-tutorial guard against a hang; the budget is ~20 s each with EED_FAST=1 (measured in the
report of issue 8, not asserted here: speed is checked by benchmarks, not by timed unit tests)."""

ids = [p.stem for p in TUTORIALS]


def _package_definitions() -> set[str]:
    """Names of the top-level functions and classes defined anywhere in the ``eed`` package."""
    names: set[str] = set()
    for path in (ROOT / "eed").rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                if not node.name.startswith("_"):
                    names.add(node.name)
    return names


def test_the_series_exists_and_is_numbered_in_order():
    assert TUTORIALS, f"no tutorials found under {TUTORIALS_DIR}"
    numbers = [int(p.name[:2]) for p in TUTORIALS]
    assert numbers == list(range(1, len(numbers) + 1)), f"tutorial numbers must run 01, 02, ...: {numbers}"
    readme = (TUTORIALS_DIR / "README.md").read_text(encoding="utf-8")
    for p in TUTORIALS:
        assert p.name in readme, f"tutorials/README.md does not list {p.name}"


@pytest.mark.parametrize("path", TUTORIALS, ids=ids)
def test_tutorial_runs_as_a_script(path: Path, tmp_path: Path, record_property):
    env = dict(os.environ, EED_FAST="1", MPLBACKEND="Agg", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0")
    start = time.perf_counter()
    cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        proc = subprocess.run([sys.executable, str(path)], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"{path.name} did not finish within {TIMEOUT_S} s\n--- stderr ---\n{exc.stderr}")
    elapsed = time.perf_counter() - start
    cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    record_property("wall_seconds", round(elapsed, 2))
    record_property("cpu_seconds", round(cpu, 2))
    print(f"{path.name}: {elapsed:.1f} s wall, {cpu:.1f} s CPU")
    assert proc.returncode == 0, (
        f"{path.name} failed (exit {proc.returncode}) after {elapsed:.1f} s\n"
        f"--- stderr ---\n{proc.stderr[-6000:]}\n--- stdout (tail) ---\n{proc.stdout[-2000:]}")
    pngs = sorted(tmp_path.glob("*.png"))
    assert pngs, f"{path.name} saved no figure (expected *.png in its working directory)"
    assert all(p.stat().st_size > 5_000 for p in pngs), {p.name: p.stat().st_size for p in pngs}


@pytest.mark.parametrize("path", TUTORIALS, ids=ids)
def test_tutorial_is_a_notebook_without_outputs(path: Path):
    nb = jupytext.read(path)
    kinds = [c.cell_type for c in nb.cells]
    assert kinds.count("markdown") >= 3 and kinds.count("code") >= 3, kinds
    first = nb.cells[0]
    assert first.cell_type == "markdown" and first.source.lstrip().startswith("# "), (
        "the first cell must be a markdown title '# ...'")
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.get("outputs"), f"{path.name}: a code cell holds outputs"
            assert cell.get("execution_count") in (None,), f"{path.name}: a code cell has an execution count"
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# ---\n# jupyter:"), f"{path.name} lacks the jupytext header"
    for marker in ("# Out[", "image/png", "data:image", '"outputs":'):
        assert marker not in text, f"{path.name} holds stored output ({marker!r})"
    assert not re.search(r"[A-Za-z0-9+/]{400,}", text), f"{path.name} holds a long base64-like blob"


def test_no_notebook_files_are_committed_next_to_the_scripts():
    assert not list(TUTORIALS_DIR.glob("*.ipynb")), "commit the percent .py, not .ipynb (outputs)"


@pytest.mark.parametrize("path", TUTORIALS, ids=ids)
def test_tutorial_imports_the_package_and_copies_none_of_it(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert "eed" in imported, f"{path.name} does not import the eed package"
    package = _package_definitions()
    assert len(package) > 20, "could not read the package's definitions"
    defined = {n.name for n in ast.walk(tree)
               if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
    copied = sorted(defined & package)
    assert not copied, f"{path.name} redefines package names {copied}: import them instead"
