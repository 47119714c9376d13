"""The evolution loop's host work at paper scale, without physics: `Sweep` over the given configs and
seeds with an instant engine in place of the real one, timing each phase of a generation
(reproduction on MultiNEAT, RevDE and the learning bookkeeping, survivor selection, the database
write with the descriptors and genome texts it computes, the orbax checkpoint). On a GPU run this
work sits between engine calls, so the GPU idles through it; the study's GPU-hour estimates count
only steps. `host_s` is a generation's wall less the instant engine's own time (building its zero
trajectories).

The instant engine scores a candidate by 1 / (1 + mean((p - 1)^2)), so RevDE selects and the
populations change as in a run, and returns zero trajectories of the episode's sample count. Its
fitness is positive, so a robot without hinges (0) is never a generation's best here, and the
resting episode a run simulates on C MuJoCo for such a best robot (`resting_samples`, inside the
database write) is not part of these timings. Bodies, brains and the operators are the real ones.

    python benchmarks/loop_overhead.py configs/paper/reference/navigation-asexual-darwinian.yaml \\
        --seeds 0 --generations 4 --out benchmarks/results/loop_overhead_navigation_1_cpu.json
"""

from __future__ import annotations

import argparse
import collections
import functools
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance, write_json  # noqa: E402

from mjxevo.config import load_experiment  # noqa: E402
from mjxevo.evolve import run as run_module  # noqa: E402
from mjxevo.evolve.run import Sweep, engine_key, parse_seeds  # noqa: E402
from mjxevo.sim.engine import EngineResult  # noqa: E402
from mjxevo.sim.timing import episode_schedule  # noqa: E402

TIMES: dict[str, float] = collections.defaultdict(float)


class InstantEngine:
    def __init__(self, timestep: float) -> None:
        self.timestep = timestep
        self.calls = 0
        self.episodes = 0

    def evaluate(self, bodies, params, task, duration=None) -> EngineResult:
        t0 = time.perf_counter()
        self.calls += 1
        samples = episode_schedule(duration, self.timestep).sample_steps.size
        fitness = [1.0 / (1.0 + np.mean((np.asarray(p) - 1.0) ** 2, axis=1)) for p in params]
        self.episodes += sum(len(p) for p in params)
        out = EngineResult(fitness, [np.zeros((len(p), samples, 7)) for p in params])
        TIMES["engine (instant)"] += time.perf_counter() - t0
        return out


def _timed(name: str, fn: Callable) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            TIMES[name] += time.perf_counter() - t0

    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("configs", nargs="+", type=Path)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--generations", type=int, default=3, help="generations to time (0 is the initial population)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    configs = [load_experiment(c) for c in args.configs]
    runs = [(c, s) for c in configs for s in parse_seeds(args.seeds)]
    for name in ("initial_population", "select_parents", "reproduce", "select_survivors", "learn"):
        setattr(run_module, name, _timed(name, getattr(run_module, name)))
    Sweep._write = _timed("database write (descriptors, genome texts)", Sweep._write)
    Sweep._checkpoint = _timed("checkpoint", Sweep._checkpoint)
    engines = {engine_key(c): InstantEngine(c.physics.timestep) for c in configs}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sweep = Sweep(runs, Path(tmp) / "out", progress=False, engines=dict(engines), stop_after=1)
        try:
            for g in range(args.generations):
                TIMES.clear()
                t0 = time.perf_counter()
                sweep.run()
                wall = time.perf_counter() - t0
                phases = dict(TIMES)
                phases["learn less engine"] = phases.get("learn", 0.0) - phases.get("engine (instant)", 0.0)
                host = wall - phases.get("engine (instant)", 0.0)
                rows.append({"generation": g, "wall_s": wall, "host_s": host, "host_per_run_s": host / len(runs),
                             "phases_s": {k: round(v, 4) for k, v in sorted(phases.items())}})
                print(f"generation {g}: host {host:.2f} s for {len(runs)} runs ({host / len(runs):.3f} s a run; wall {wall:.2f}); "
                      + ", ".join(f"{k} {v:.2f}" for k, v in sorted(phases.items())), flush=True)
        finally:
            sweep.close()
    result = {
        "what": "the evolution loop's host work per generation at the configs' scale, physics replaced by an instant engine",
        "configs": [str(c) for c in args.configs],
        "seeds": args.seeds,
        "runs": len(runs),
        "population": [configs[0].evolution.population_size, configs[0].evolution.offspring_size],
        "learning": [configs[0].learning.population_size, configs[0].learning.generations],
        "engine_calls": sum(e.calls for e in engines.values()),
        "generations": rows,
        **provenance(),
    }
    write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
