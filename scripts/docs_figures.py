"""Regenerate the figures README.md shows: scenario 1, both controllers, from `rvz compare --plots`.

    .venv/bin/python scripts/docs_figures.py          # writes docs/scenario1-trajectories.png and
                                                      # docs/scenario1-relative_errors.png

The runs are made in a scratch directory with `rvz compare --scenario 1 --plots`; only the two figures the
README embeds are copied into docs/ (as 256-colour PNGs, each under 200 KB). They are the paper's Fig. 3/4 (paths) and
Fig. 6 (relative errors) for rvz's runs.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FIGURES = ("scenario1-trajectories.png", "scenario1-relative_errors.png")
MAX_BYTES = 200_000


def shrink_png(source: Path, target: Path) -> None:
    """The same picture as a 256-colour palette PNG (line plots lose nothing visible; a third of the size)."""
    from PIL import Image

    with Image.open(source) as image:
        image.convert("RGB").quantize(colors=256).save(target, optimize=True)


def main() -> int:
    from typer.testing import CliRunner

    from rvzcli.cli import app

    with tempfile.TemporaryDirectory(prefix="rvz-docs-") as tmp:
        out = Path(tmp) / "compare"
        result = CliRunner().invoke(app, ["compare", "--scenario", "1", "--plots", "--out", str(out), "-q"])
        if result.exit_code != 0:
            print(result.output, file=sys.stderr)
            return 1
        DOCS.mkdir(exist_ok=True)
        for name in FIGURES:
            target = DOCS / name
            shrink_png(out / "plots" / name, target)
            size = target.stat().st_size
            print(f"wrote {target.relative_to(ROOT)} ({size / 1000:.0f} KB)")
            if size > MAX_BYTES:
                print(f"{target}: larger than {MAX_BYTES / 1000:.0f} KB", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
