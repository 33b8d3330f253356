"""Command line: ``petlab simulate --config FILE|paper [--strategy S] [--horizon T] [--seed K] --out DIR``,
``petlab sweep --grid GRID.toml --out DIR [--scheduler tcp://...] [--workers K]`` and ``petlab --version``
(``python -m petlab`` is the same).  ``--config paper`` is the paper's example shipped with the package,
so the command works from any folder; results go only to ``--out``.

Every option is also settable in the TOML file; options given here win.  A bad input
prints one line ``petlab: error: <message>`` to stderr and exits with status 2; so does a
numerical failure petlab did not anticipate (the line then names the command and the failure).
"""

from __future__ import annotations

import argparse
import sys

from numpy.linalg import LinAlgError

from ._validate import PetlabError
from .strategies import STRATEGY_NAMES

__all__ = ["main", "build_parser"]

#: ``--config paper``: the paper's example (package data), from any folder.
PAPER = "paper"


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = argparse.ArgumentParser(prog="petlab", description="Periodic event-triggered consensus with delays")
    ap.add_argument("--version", action="version", version=f"petlab {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="simulate one configuration and write meta.json, events.csv, states.npz")
    s.add_argument("--config", required=True, help=f"TOML run configuration, or {PAPER!r} for the paper's example shipped with petlab "
                   "(petlab/data/paper_example.toml)")
    s.add_argument("--strategy", help="triggering strategy, one of " + ", ".join(STRATEGY_NAMES)
                   + " (options as name:key=value,...; overrides [run] strategy)")
    s.add_argument("--horizon", type=float, help="final time in seconds (overrides [run] horizon)")
    s.add_argument("--seed", type=int, help="random seed (overrides [run] seed)")
    s.add_argument("--eta", type=float, help="eta of the threshold (overrides [trigger] eta)")
    s.add_argument("--sigma", type=float, help="sigma > 0 (overrides [trigger] sigma; Theorems 2 and 3 ask sigma < 1)")
    s.add_argument("--b", type=float, help="b > 0 (overrides [trigger] b)")
    s.add_argument("--allow-unstable", action="store_true",
                   help="run even when periodic sampling diverges at this sampling period ([run] allow_unstable)")
    s.add_argument("--memory-limit", metavar="SIZE",
                   help='refuse runs needing more memory, e.g. "2 GiB" (default: half the available memory; '
                        "[run] memory_limit)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--progress", action="store_true", help="show a progress bar")
    w = sub.add_parser("sweep", help="run a parameter grid (local processes or dask); writes sweep.csv, meta.json, runs/")
    w.add_argument("--grid", required=True, help="TOML grid file with [base], [grid], [sweep] (see data/sweep_example.toml)")
    w.add_argument("--out", required=True, help="output folder (a sweep started again there resumes)")
    w.add_argument("--scheduler", help="dask scheduler address tcp://host:port (default: local worker processes)")
    w.add_argument("--workers", type=int, help="local worker processes (default: the number of CPUs)")
    w.add_argument("--no-resume", action="store_true", help="run every point again, ignoring results in --out")
    w.add_argument("--progress", action="store_true", help="show a progress bar")
    return ap


def _simulate(args) -> int:
    from .config import load_config, load_paper_example, run_config
    from .io import write_run
    from .preflight import parse_memory_limit

    cfg = load_paper_example() if args.config == PAPER else load_config(args.config)
    overrides = {k: getattr(args, k) for k in ("strategy", "horizon", "seed", "eta", "sigma", "b")
                 if getattr(args, k) is not None}
    if args.allow_unstable:
        overrides["allow_unstable"] = True
    if args.memory_limit is not None:
        overrides["memory_limit"] = parse_memory_limit("--memory-limit", args.memory_limit)
    if overrides:
        cfg = cfg.replace(**overrides)
    result = run_config(cfg, progress=args.progress)
    write_run(result, args.out, extra_meta={"delay_set_steps": cfg.delay_set_steps, "config": cfg.source})
    s = result.summary()
    print(f"{result.strategy}: broadcasts {s['broadcasts']}, final disagreement {s['final_disagreement']:.4g}"
          f" -> {args.out}")
    return 0


def _sweep(args) -> int:
    from .sweep import load_grid, run_sweep

    res = run_sweep(load_grid(args.grid), args.out, scheduler=args.scheduler, workers=args.workers,
                    resume=not args.no_resume, progress=args.progress)
    print(f"sweep: {res.n_runs} runs ({res.n_reused} reused, {res.n_computed} computed; {res.executor}) "
          f"in {res.wall_s:.1f} s -> {res.csv}")
    return 0


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0, or 2 with one ``petlab: error:`` line on stderr)."""
    ap = build_parser()
    args = ap.parse_args(argv)
    commands = {"simulate": _simulate, "sweep": _sweep}
    try:
        return commands[args.command](args)
    except PetlabError as exc:
        print(f"{ap.prog}: error: {_one_line(exc)}", file=sys.stderr)
    except OSError as exc:  # e.g. --out names an existing file or a folder without write permission
        where = f" {exc.filename!r}" if exc.filename else ""
        print(f"{ap.prog}: error: cannot write the results{where}: {exc.strerror or exc}", file=sys.stderr)
    except MemoryError as exc:  # the pre-flight estimate was too low, or another process took the memory
        print(f"{ap.prog}: error: {args.command} ran out of memory ({_one_line(exc)}); lower run.horizon, raise "
              "trigger.sampling_period, or set a lower --memory-limit so the pre-flight refuses it", file=sys.stderr)
    except (ArithmeticError, ValueError, TypeError, LinAlgError) as exc:
        # last resort: a numerical failure that petlab did not convert into a PetlabError where it arose
        print(f"{ap.prog}: error: {args.command} failed in a numerical routine ({type(exc).__name__}: "
              f"{_one_line(exc)}); some input is outside what can be computed in floating point", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
