"""How much do petlab's results move from machine to machine?  The measurement behind ``petlab.precision``.

The same ``environment.lock`` gives the same OpenBLAS on every x86-64 machine, but the wheel is a
DYNAMIC_ARCH build that picks its kernels by CPU, and numba compiles the simulation kernel for the CPU
it runs on (with or without fused multiply-adds).  This machine can imitate others:

* ``OPENBLAS_CORETYPE=Prescott`` (SSE kernels), ``Sandybridge`` (AVX), ``Haswell`` (AVX2 + FMA; the one
  this build picks on an AVX2 machine such as the one the repository is built on);
* ``NUMBA_CPU_NAME=generic``: the kernel compiled for a generic x86-64, without FMA (its own
  ``NUMBA_CACHE_DIR``, so the cache of the usual build is not mixed in).

``python benchmarks/precision_probe.py --out build/precision`` computes, in one fresh process per
imitated machine, the quantities every product is made of at full precision (``repr``): the report's
numbers (linear algebra, quadrature, fixed points, exact simulations of the paper's example, the
continuous protocol), the three sweeps of notebook 10, one batch of each rule of the comparison, the
certificates of one rule with its σ search, and the atlas rows of four systems.  It then prints, per
group of quantities, the largest relative difference to the first machine, and every integer, string
or boolean that differs (a decision: an event count, a status, a bisection step).  Nothing is written
outside ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

MACHINES = {
    "haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "generic-kernel": {"NUMBA_CPU_NAME": "generic"},
    "prescott+generic": {"OPENBLAS_CORETYPE": "Prescott", "NUMBA_CPU_NAME": "generic"},
}


def _flat(prefix: str, obj, out: dict) -> None:
    import numpy as np

    if isinstance(obj, dict):
        for k, v in obj.items():
            _flat(f"{prefix}.{k}", v, out)
    elif isinstance(obj, (list, tuple)) or (isinstance(obj, np.ndarray) and obj.ndim > 0):
        for i, v in enumerate(list(obj)):
            _flat(f"{prefix}[{i}]", v, out)
    elif isinstance(obj, (bool, np.bool_)):
        out[prefix] = bool(obj)
    elif isinstance(obj, (int, np.integer)):
        out[prefix] = int(obj)
    elif isinstance(obj, (float, np.floating)):
        out[prefix] = float(obj)
    elif isinstance(obj, str) or obj is None:
        out[prefix] = obj
    elif hasattr(obj, "__dict__"):
        _flat(prefix, {k: v for k, v in vars(obj).items() if not k.startswith("_")}, out)


def _table(prefix: str, df, out: dict, key_cols=()) -> None:
    for i, row in enumerate(df.to_dict("records")):
        key = "/".join(str(row[k]) for k in key_cols) if key_cols else str(i)
        for col, v in row.items():
            if col.endswith("_s") or col in key_cols:
                continue  # wall times
            _flat(f"{prefix}[{key}].{col}", v, out)


def probe_atlas_systems() -> dict:
    """The atlas rows of every system of the atlas on three graphs (the designs are per system)."""
    from petlab.products import atlas

    out: dict = {}
    graphs = atlas.graph_cases()[::40]
    df, _ = atlas.build_atlas(graphs=graphs, workers=2)
    _table("atlas_all", df.drop(columns=["P"]), out, key_cols=("system", "graph"))
    return out


def probe() -> dict:
    """The quantities, flattened to ``{name: value}`` (group = the name's first component)."""
    import tempfile

    import numpy as np

    import petlab
    from petlab import bounds, sweep
    from petlab.products import atlas, certificate_tables, compare, report

    out: dict = {}
    cfg = petlab.load_paper_example()
    rep = report.build_report(cfg.replace(horizon=20.0), substeps=10, printed_rule=True, atlas_rows=False)
    for k, v in rep.values.items():
        if k in ("main_check", "printed_check", "printed_summary"):
            continue
        _flat(f"report.{k}", v, out)
    s = cfg.system()
    t1 = s.theorem1()
    out["linalg.null_space_residual"] = t1.null_space_residual
    out["linalg.max_nonzero"] = t1.max_nonzero
    out["linalg.beta"] = t1.beta
    out["linalg.lambda2"] = s.graph.lambda2
    w = np.linalg.eigvalsh(np.kron(s.graph.laplacian, s.P))
    out["linalg.lambda_min_Lhat_abs"] = abs(float(w[0]))
    ups = bounds.upsilon(s, cfg.delay_bound)
    _flat("quad", {"Upsilon": ups.value, "Upsilon_err": ups.abserr,
                   "Upsilon_gl": bounds.upsilon_gauss_legendre(s, cfg.delay_bound)}, out)
    for strategy in ("theorem3-state", "theorem2", "zoh", "periodic"):
        r = petlab.run_config(cfg, strategy=strategy, horizon=20.0)
        sm = r.summary()
        _flat(f"sim.{strategy}", {"broadcasts": sm["broadcasts"], "final": sm["final_disagreement"],
                                  "min_iet": sm["min_inter_event_time"],
                                  "events": int(r.triggered.sum()), "V_end": float(r.V[-1])}, out)
    tmp = Path(tempfile.mkdtemp(prefix="petlab-probe-"))
    base = {"base": {"config": "paper_example.toml", "run": {"horizon": 5.0}}}
    axes = {"eta": {"eta": [1.0, 2.0, 5.0, 10.85, 20.0, 50.0]}, "h": {"sampling_period": [0.001, 0.002, 0.004,
            0.007, 0.014]}, "d": {"delay_bound": [0.002, 0.004, 0.008, 0.014, 0.02, 0.028]}}
    from petlab.paths import package_file

    for name, axis in axes.items():
        g = sweep.grid_from_dict({**base, "grid": {**axis, "seed": [0, 1]}}, base_dir=package_file("paper_example.toml").parent,
                                 source="probe")
        res = sweep.run_sweep(g, tmp / name, workers=1, resume=False, wall_times=False)
        _table(f"sweep_{name}", res.table.drop(columns=["key"]), out)
    batches = compare.comparison_batches()
    seen = set()
    for b in batches:
        if (b.system, b.rule) in seen or b.system not in ("paper", "unstable-3"):
            continue
        seen.add((b.system, b.rule))
        for row in compare.run_batch(b):
            _flat(f"compare.{b.system}/{b.rule}/{row['seed']}", {k: row[k] for k in
                  ("broadcasts", "mean_disagreement", "final_disagreement", "tail_disagreement")}, out)
    ct = certificate_tables.certificate_table(cfg, rules=("theorem2", "relative"), delays=("none",), attack_runs=4)
    _table("certificates", ct, out, key_cols=("rule", "case"))
    systems = [c for c in atlas.system_cases() if c.family in ("paper", "double-integrator", "hurwitz")][:4]
    graphs = atlas.graph_cases()[::6]
    df, _ = atlas.build_atlas(systems=systems, graphs=graphs, workers=1)
    _table("atlas", df.drop(columns=["P"]), out, key_cols=("system", "graph"))
    return out


def compare_runs(runs: dict) -> str:
    """A table: per group, the largest relative difference to the first run, and the decisions that differ."""
    names = list(runs)
    ref = runs[names[0]]
    lines = [f"reference: {names[0]}; {len(ref)} quantities", ""]
    groups: dict = {}
    for key, a in ref.items():
        g = key.split(".")[0].split("[")[0]
        st = groups.setdefault(g, {"n": 0, "rel": {m: 0.0 for m in names[1:]}, "abs_tiny": {m: 0.0 for m in names[1:]},
                                   "decisions": []})
        st["n"] += 1
        for m in names[1:]:
            b = runs[m].get(key)
            if isinstance(a, float) and isinstance(b, (float, int)) and not isinstance(b, bool):
                if math.isnan(a) and math.isnan(b) or a == b:
                    continue
                if not (math.isfinite(a) and math.isfinite(b)):
                    st["decisions"].append((key, m, a, b))
                    continue
                scale = max(abs(a), abs(b))
                if scale < 1e-9:  # a round-off-level quantity: its absolute change
                    st["abs_tiny"][m] = max(st["abs_tiny"][m], abs(a - b))
                else:
                    st["rel"][m] = max(st["rel"][m], abs(a - b) / scale)
            elif a != b:
                st["decisions"].append((key, m, a, b))
    head = f"{'group':16s} {'n':>6s} " + " ".join(f"{m:>18s}" for m in names[1:])
    lines += ["largest relative difference to the reference (quantities above 1e-9 in size):", head]
    for g, st in groups.items():
        lines.append(f"{g:16s} {st['n']:6d} " + " ".join(f"{st['rel'][m]:18.2e}" for m in names[1:]))
    lines += ["", "largest absolute difference of the quantities below 1e-9 (round-off level):", head]
    for g, st in groups.items():
        if any(st["abs_tiny"].values()):
            lines.append(f"{g:16s} {st['n']:6d} " + " ".join(f"{st['abs_tiny'][m]:18.2e}" for m in names[1:]))
    lines += ["", "decisions (integers, strings, booleans, non-finite values) that differ:"]
    n_dec = 0
    for g, st in groups.items():
        for key, m, a, b in st["decisions"]:
            n_dec += 1
            lines.append(f"  {key} [{m}]: {a!r} -> {b!r}")
    if not n_dec:
        lines.append("  none")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="build/precision", help="folder of the per-machine JSON files")
    ap.add_argument("--machines", nargs="*", default=list(MACHINES), help=f"some of {', '.join(MACHINES)}")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # the child: probe this process, write OUT/NAME.json
    ap.add_argument("--atlas-systems", action="store_true",
                    help="probe every system of the atlas on three graphs instead (OUT/atlas-NAME.json)")
    ap.add_argument("--report-only", action="store_true", help="compare the JSON files already in --out")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    prefix = "atlas-" if args.atlas_systems else ""
    if args.one:
        t0 = time.time()
        data = probe_atlas_systems() if args.atlas_systems else probe()
        (out / f"{prefix}{args.one}.json").write_text(json.dumps(data, indent=0, sort_keys=True))
        print(f"{args.one}: {len(data)} quantities in {time.time() - t0:.0f} s", flush=True)
        return 0
    if not args.report_only:
        for m in args.machines:
            env = {**os.environ, **MACHINES[m]}
            if "NUMBA_CPU_NAME" in MACHINES[m]:
                env["NUMBA_CACHE_DIR"] = str((out / f"numba-cache-{m}").resolve())
            subprocess.run([sys.executable, __file__, "--out", str(out), "--one", m,
                            *(["--atlas-systems"] if args.atlas_systems else [])], env=env, check=True)
    runs = {m: json.loads((out / f"{prefix}{m}.json").read_text()) for m in args.machines
            if (out / f"{prefix}{m}.json").exists()}
    text = compare_runs(runs)
    (out / f"{prefix}report.txt").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
