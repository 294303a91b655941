"""papers/kuo2023_eed/equations.md covers every numbered equation (1)-(38), and every function and
test it names exists."""

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "papers" / "kuo2023_eed" / "equations.md"
CODE = re.compile(r"`((?:eed|viz|hardware)/[\w/]+)\.py::(\w+)`")
TEST = re.compile(r"`(tests/[\w/]+\.py)::(\w+)`")


def rows():
    out = {}
    for line in MAP.read_text().splitlines():
        m = re.match(r"\|\s*\((\d+)\)\s*\|", line)
        if m:
            out[int(m.group(1))] = line
    return out


def test_every_equation_has_a_row():
    assert sorted(rows()) == list(range(1, 39))


@pytest.mark.parametrize("eq", range(1, 39))
def test_row_points_to_existing_code_and_tests(eq):
    line = rows()[eq]
    code, tests = CODE.findall(line), TEST.findall(line)
    if "planned in issue:" in line:
        assert not tests or code, f"Eq. ({eq}) is planned but names tests"
        return
    assert code, f"Eq. ({eq}) names no implementation"
    assert tests, f"Eq. ({eq}) names no test"
    for path, name in code:
        module = importlib.import_module(path.replace("/", "."))
        assert hasattr(module, name), f"Eq. ({eq}): {path}.py has no {name}"
    for path, name in tests:
        text = (ROOT / path).read_text()
        assert re.search(rf"^def {name}\(", text, re.M), f"Eq. ({eq}): {path} has no test {name}"
