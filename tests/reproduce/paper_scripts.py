"""Import a script of ``papers/kuo2023_eed/scripts/`` (not a package) for its tests."""

import importlib.util
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[2] / "papers" / "kuo2023_eed" / "scripts"


def load_script(name: str):
    """The module of ``papers/kuo2023_eed/scripts/<name>.py``, freshly executed."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
