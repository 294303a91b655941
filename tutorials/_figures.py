"""Where the tutorials save their figures (a helper, not a tutorial: it is not numbered).

``save(fig, name)`` writes ``name.png``. With ``EED_FAST`` set (the test suite) the picture goes to
the current working directory, so a test run never touches the repository; otherwise it goes to
``docs/img/`` next to this folder, where the README's pictures live. Figures are saved at a modest
resolution so that the committed PNGs stay small (< 150 kB).
"""

from __future__ import annotations

import os
from pathlib import Path

FAST = bool(os.environ.get("EED_FAST"))
"""True under the test suite: shortened simulations, figures to the working directory."""

IMG_DIR = Path(__file__).resolve().parents[1] / "docs" / "img"


def save(fig, name: str, dpi: int = 90) -> Path:
    """Save ``fig`` as ``name.png`` (``docs/img/`` normally, the working directory under EED_FAST)."""
    out_dir = Path.cwd() if FAST else IMG_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    print(f"saved {path} ({path.stat().st_size / 1e3:.0f} kB)")
    return path
