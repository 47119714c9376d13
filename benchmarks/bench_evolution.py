"""Wall time per generation of the full experiment at paper scale, extrapolated to a 30-generation run.

    python benchmarks/bench_evolution.py configs/paper/reference/rotation-sexual-lamarckian.yaml --seeds 0 --generations 2 --out one.json
    python benchmarks/bench_evolution.py configs/paper/reference/*.yaml --seeds 0-1 --generations 2 --out sweep.json

Generation 0 learns the 50 initial robots, later generations 25 children each. The estimate of a full
run is t(gen 0) + 29 * (t(gen 1) - c(gen 1)) + c(gen 1), where c is the compile time within a
generation: a later generation mostly reuses compiled programs, so generation 1's compile is counted
once (and generation 0's is in t(gen 0)). Later generations may still meet a new template or bucket
and compile it (seconds each on a warm cache), which the estimate leaves out.
`estimated_full_run_s_without_compile` drops all compile time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_engine import _write, card, warp_version  # noqa: E402

from mjxevo.config import ENGINES, load_experiment  # noqa: E402
from mjxevo.evolve.run import Sweep, parse_seeds  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("configs", nargs="+", type=Path)
    p.add_argument("--seeds", default="0")
    p.add_argument("--generations", type=int, default=2, help="generations to time (2 for an estimate)")
    p.add_argument("--engine", choices=ENGINES, default=None, help="override the configs' engine")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    if a.generations < 1:
        p.error(f"--generations must be >= 1, got {a.generations}")
    import jax
    import mujoco

    configs = [load_experiment(c) for c in a.configs]
    if a.engine:
        configs = [dataclasses.replace(c, engine=a.engine) for c in configs]
    runs = [(c, s) for c in configs for s in parse_seeds(a.seeds)]
    out_dir = Path(tempfile.mkdtemp(prefix="mjxevo-bench-"))
    sweep = Sweep(runs, out_dir, progress=False, verbose=True)
    result = {
        "command": " ".join(sys.argv),
        "card": card(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "mujoco": mujoco.__version__,
        "warp": warp_version(),
        "runs": len(runs),
        "configs": [str(c) for c in a.configs],
        "engine": configs[0].engine,
        "generations": [],
    }
    gens = configs[0].evolution.generations
    compiled = 0.0
    for g in range(a.generations):
        t0 = time.perf_counter()
        stats = sweep.step()
        wall = time.perf_counter() - t0
        # one engine per (engine, physics, semantics): a sweep of both tasks has two of a kind
        engines = {f"{k[0]}#{n}": dataclasses.asdict(e.stats) for n, (k, e) in enumerate(sweep.engines.items())}
        result["engines"] = engines
        result["warp_steps_per_call"] = sorted({e.warp_steps_per_call for e in sweep.engines.values() if getattr(e, "impl", None) == "warp"})
        result["compile_s"] = sum(e["compile_s"] for e in engines.values())
        result["generations"].append({"generation": g, "wall_s": wall, "compile_s": result["compile_s"] - compiled, **stats})
        compiled = result["compile_s"]
        print(json.dumps(result["generations"][-1]), flush=True)
        times = [t["wall_s"] for t in result["generations"]]
        if len(times) >= 2:  # gen 0 learns 50 robots, every later one 25
            c0, c1 = (t["compile_s"] for t in result["generations"][:2])
            result["estimated_full_run_s"] = times[0] + (gens - 1) * (times[1] - c1) + c1
            result["estimated_full_run_s_without_compile"] = times[0] - c0 + (gens - 1) * (times[1] - c1)
        _write(a.out, result)  # after every generation, so a killed benchmark keeps its figures
    sweep.close()
    if len(times) < 2:
        print(f"gen0 {times[0]:.1f} s, compile {result['compile_s']:.1f} s (time 2 generations for an estimate)")
        return
    t0, t1, compile_s = times[0], times[1], result["compile_s"]
    print(f"gen0 {t0:.1f} s, gen1 {t1:.1f} s, compile {compile_s:.1f} s -> {gens} generations ~ {result['estimated_full_run_s'] / 60:.1f} min for {len(runs)} run(s)")


if __name__ == "__main__":
    main()
