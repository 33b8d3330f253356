"""``make figures``: execute every notebook headless with papermill, deterministically.

Each ``notebooks/NN_*.ipynb`` is executed in place with an explicit kernel, so the
committed notebooks keep their outputs (nbval's reference).  Volatile metadata that
papermill and nbclient write (start/end times, durations) is removed afterwards, so a
second run changes no byte.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from .paths import NOTEBOOKS, ROOT

__all__ = ["notebook_paths", "run_notebooks", "normalise_notebook", "main"]

_VOLATILE_CELL_KEYS = ("execution",)
_WIDGET_MIME = "application/vnd.jupyter.widget-view+json"


def notebook_paths(folder: Path = NOTEBOOKS) -> list[Path]:
    """Notebooks in reading order (``NN_name.ipynb``)."""
    return sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb"))


def normalise_notebook(path: Path) -> None:
    """Strip timestamps, durations and widget state (random model ids) so that re-execution is byte-stable."""
    from .io import write_bytes_atomic

    nb = json.loads(path.read_text())
    # widget state carries random model ids; headless it is meaningless (the text repr stays)
    nb.get("metadata", {}).pop("widgets", None)
    pm = nb.get("metadata", {}).get("papermill")
    if pm is not None:
        for k in ("start_time", "end_time", "duration", "input_path", "output_path", "environment_variables"):
            pm.pop(k, None)
    for cell in nb.get("cells", []):
        for out in cell.get("outputs", []):
            out.get("data", {}).pop(_WIDGET_MIME, None)
        md = cell.get("metadata", {})
        for k in _VOLATILE_CELL_KEYS:
            md.pop(k, None)
        if "papermill" in md:
            for k in ("start_time", "end_time", "duration", "exception", "status"):
                md["papermill"].pop(k, None)
            if not md["papermill"]:
                md.pop("papermill")
    text = json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"
    write_bytes_atomic(path, text.encode())


def run_notebooks(kernel: str = "petlab", only: list[str] | None = None) -> list[tuple[str, float]]:
    """Execute the notebooks in place; returns (name, seconds) per notebook."""
    import papermill as pm

    env_backup = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "agg"
    timings = []
    try:
        for nb in notebook_paths():
            if only and nb.stem not in only and nb.name not in only:
                continue
            t0 = time.perf_counter()
            pm.execute_notebook(
                str(nb), str(nb), kernel_name=kernel, cwd=str(NOTEBOOKS), progress_bar=False,
                log_output=False, request_save_on_cell_execute=False,
            )
            normalise_notebook(nb)
            timings.append((nb.name, time.perf_counter() - t0))
            print(f"  ran {nb.relative_to(ROOT)} in {timings[-1][1]:.1f} s", flush=True)
    finally:
        if env_backup is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = env_backup
    return timings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.pipeline")
    sub = ap.add_subparsers(dest="command", required=True)
    f = sub.add_parser("figures", help="execute every notebook with papermill; they write figures/ and data/")
    f.add_argument("--kernel", default="petlab")
    f.add_argument("--only", nargs="*", help="notebook stems to run (default: all)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    timings = run_notebooks(args.kernel, args.only)
    print(f"make figures: {len(timings)} notebook(s) in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
