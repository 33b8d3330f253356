"""Project paths resolved from the package's own location, so notebooks and scripts
work from any folder."""

from pathlib import Path

__all__ = ["ROOT", "DATA", "FIGURES", "NOTEBOOKS", "PAPER_EXAMPLE"]

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
FIGURES = ROOT / "figures"
NOTEBOOKS = ROOT / "notebooks"
PAPER_EXAMPLE = DATA / "paper_example.toml"
