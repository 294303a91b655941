"""The tutorials under ``tutorials/`` are executed, read as notebooks and checked for outputs.

Every ``tutorials/[0-9][0-9]_*.py`` (jupytext percent format) is

* run as a plain script in a subprocess, in a temporary directory, with ``EED_FAST=1`` (shortened
  simulations) and ``MPLBACKEND=Agg`` (all tutorials once per module, one per CPU at a time, each
  with a timeout); a failure shows the script's stderr; wall and CPU seconds are recorded;
* required to write at least one PNG figure (under ``EED_FAST`` the figures go to the working
  directory, see ``tutorials/_figures.py``), a non-trivial one (> 5 kB);
* read by ``jupytext.read`` into a notebook with a markdown title cell, markdown and code cells,
  and no outputs, and its text must hold no stored outputs (``# Out[``, base64 image data);
* required to import the package (``import eed`` / ``from eed...``) and to define no function or
  class under the name of one the package already defines (tutorials import, they never copy).
"""

from __future__ import annotations

import ast
import functools
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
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


@functools.lru_cache(maxsize=1)
def _package_definitions() -> frozenset[str]:
    """Names of the top-level functions and classes defined anywhere in the ``eed`` package."""
    names: set[str] = set()
    for path in (ROOT / "eed").rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                if not node.name.startswith("_"):
                    names.add(node.name)
    return frozenset(names)


def test_the_series_exists_and_is_numbered_in_order():
    assert TUTORIALS, f"no tutorials found under {TUTORIALS_DIR}"
    numbers = [int(p.name[:2]) for p in TUTORIALS]
    assert numbers == list(range(1, len(numbers) + 1)), f"tutorial numbers must run 01, 02, ...: {numbers}"
    readme = (TUTORIALS_DIR / "README.md").read_text(encoding="utf-8")
    for p in TUTORIALS:
        assert p.name in readme, f"tutorials/README.md does not list {p.name}"


@dataclass
class Run:
    """Outcome of one tutorial run in its own working directory."""

    workdir: Path
    returncode: int | None     # None: killed at the timeout
    wall: float
    cpu: float
    stdout: str
    stderr: str


def _run_tutorial(path: Path, workdir: Path) -> Run:
    """Run ``path`` as a script in ``workdir`` with EED_FAST=1 and MPLBACKEND=Agg; wall and CPU seconds
    of that child alone (``os.wait4``), so that runs can proceed in parallel."""
    env = dict(os.environ, EED_FAST="1", MPLBACKEND="Agg", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0")
    out_path, err_path = workdir / "stdout.txt", workdir / "stderr.txt"
    start = time.perf_counter()
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, str(path)], cwd=workdir, env=env, stdout=out, stderr=err)
        code = None
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                code = os.waitstatus_to_exitcode(status)
                break
            if time.perf_counter() - start > TIMEOUT_S:
                proc.kill()
                _, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        proc.returncode = code if code is not None else -9      # reaped here: Popen must not wait again
    return Run(workdir, code, time.perf_counter() - start, usage.ru_utime + usage.ru_stime,
               out_path.read_text(), err_path.read_text())


@pytest.fixture(scope="module")
def runs(request, tmp_path_factory) -> dict[str, Run]:
    """Every *selected* tutorial run once, up to one per CPU at a time (each is single-threaded)."""
    selected = [item.callspec.params["path"] for item in request.session.items
                if getattr(item, "originalname", "") == "test_tutorial_runs_as_a_script"]
    jobs = {p.name: tmp_path_factory.mktemp(p.stem) for p in selected}
    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        futures = {name: pool.submit(_run_tutorial, TUTORIALS_DIR / name, wd) for name, wd in jobs.items()}
        return {name: f.result() for name, f in futures.items()}


@pytest.mark.parametrize("path", TUTORIALS, ids=ids)
def test_tutorial_runs_as_a_script(path: Path, runs, record_property):
    run = runs[path.name]
    record_property("wall_seconds", round(run.wall, 2))
    record_property("cpu_seconds", round(run.cpu, 2))
    print(f"{path.name}: {run.wall:.1f} s wall, {run.cpu:.1f} s CPU")
    assert run.returncode is not None, (
        f"{path.name} did not finish within {TIMEOUT_S} s\n--- stderr ---\n{run.stderr[-6000:]}")
    assert run.returncode == 0, (
        f"{path.name} failed (exit {run.returncode}) after {run.wall:.1f} s\n"
        f"--- stderr ---\n{run.stderr[-6000:]}\n--- stdout (tail) ---\n{run.stdout[-2000:]}")
    pngs = sorted(run.workdir.glob("*.png"))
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
