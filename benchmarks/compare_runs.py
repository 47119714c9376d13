"""Compare the per-episode fitness of `bench_engine.py` results run on the same workload.

    python benchmarks/compare_runs.py A.json B.json [C.json ...] --impl jax --out same.json

Every file must hold the same workload (`workload_sha256`). For each pair of files it reports how many
episodes got bit-identical fitness, the largest and median absolute difference and the Spearman rank
correlation: the same program run in two processes on one card shows whether the engine is
deterministic there (SPEC §0 row 18, issue 4 item 7). Bodies that either run sent to C MuJoCo
(`on_cpu`, `Engine.offloaded`) are left out and counted: C MuJoCo is deterministic, so they would
count as identical whatever the engine does.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

sys.path.insert(0, str(Path(__file__).parent))
from provenance import write_json as _write  # noqa: E402


def fitness_of(path: Path, data: dict, impl: str) -> tuple[str, list[list[float]], set[int]]:
    """The file's workload digest, its first `impl` engine run's per-body fitness and offloaded bodies."""
    runs = [r for r in data.get("engine_runs", []) if r.get("impl") == impl and "fitness" in r]
    if not runs:
        sys.exit(f"{path}: no engine run of impl {impl!r} with per-episode fitness")
    return data["workload_sha256"], runs[0]["fitness"], set(runs[0].get("on_cpu", ()))


def compare(paths: list[Path], impl: str) -> dict:
    files = {str(p): json.loads(p.read_text()) for p in paths}
    loaded = {name: fitness_of(Path(name), data, impl) for name, data in files.items()}
    workloads = {w for w, _, _ in loaded.values()}
    if len(workloads) != 1:
        sys.exit(f"the files hold different workloads: {sorted(workloads)}")
    pairs = []
    for (a, (_, fa, ca)), (b, (_, fb, cb)) in itertools.combinations(loaded.items(), 2):
        off = ca | cb
        keep = [i for i in range(len(fa)) if i not in off]
        x = np.asarray([v for i in keep for v in fa[i]], np.float64)
        y = np.asarray([v for i in keep for v in fb[i]], np.float64)
        left_out = sum(len(fa[i]) for i in off)
        if x.size < 2:
            sys.exit(f"{a} vs {b}: {x.size} episodes left once the {left_out} on C MuJoCo are left out")
        diff = np.abs(x - y)
        pairs.append(
            dict(a=a, b=b, episodes=int(x.size), on_cpu_left_out=left_out, identical=int(np.sum(x == y)),
                 max_abs_diff=float(diff.max()), median_abs_diff=float(np.median(diff)), spearman=float(spearmanr(x, y).statistic))
        )
    # the runs' card and versions, from the files themselves (this comparison runs on any host)
    sources = {name: {k: data.get(k) for k in ("card", "jax", "mujoco", "warp", "command")} for name, data in files.items()}
    same = {k: next(iter(v)) for k in ("card", "jax", "mujoco", "warp") if len(v := {s[k] for s in sources.values()}) == 1}
    return dict(command=" ".join(sys.argv), impl=impl, workload_sha256=workloads.pop(), **same,
                episodes=pairs[0]["episodes"] + pairs[0]["on_cpu_left_out"], sources=sources, pairs=pairs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path)
    ap.add_argument("--impl", default="jax", choices=["jax", "warp"])
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    if len(a.results) < 2:
        ap.error("give at least two result files")
    report = compare(a.results, a.impl)
    print("| a | b | identical | on C MuJoCo, left out | max abs diff | median abs diff | Spearman |\n|---|---|---|---|---|---|---|")
    for p in report["pairs"]:
        print(f"| {Path(p['a']).name} | {Path(p['b']).name} | {p['identical']} / {p['episodes']} | {p['on_cpu_left_out']} | "
              f"{p['max_abs_diff']:.3g} | {p['median_abs_diff']:.3g} | {p['spearman']:.3f} |")
    if a.out:
        _write(a.out, report)


if __name__ == "__main__":
    main()
