"""Plotting helpers: each returns a matplotlib Figure and never saves or shows by itself.

Saving happens in one place, :func:`save_figure`, which writes PDF and PNG with
metadata stripped of dates so that ``make figures`` is byte-reproducible.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

from .io import write_bytes_atomic
from .paths import FIGURES

__all__ = ["save_figure", "FIGURE_FORMATS"]

FIGURE_FORMATS = ("pdf", "png")
_METADATA = {
    "pdf": {"CreationDate": None, "ModDate": None, "Producer": None, "Creator": "petlab"},
    "png": {"Software": None},
    "svg": {"Date": None, "Creator": "petlab"},
}


def save_figure(fig, name: str, folder: Path | str = FIGURES, formats=FIGURE_FORMATS, dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``folder/name.<fmt>`` for each format, atomically and deterministically.

    Dates are removed from the metadata, and ``svg.hashsalt`` is fixed, so the same figure
    gives the same bytes on every run.  Returns the written paths.
    """
    folder = Path(folder)
    out = []
    with matplotlib.rc_context({"svg.hashsalt": "petlab", "pdf.compression": 6}):
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, metadata=_METADATA.get(fmt))
            path = folder / f"{name}.{fmt}"
            write_bytes_atomic(path, buf.getvalue())
            out.append(path)
    return out
