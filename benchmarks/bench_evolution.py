"""Wall time per generation of the full experiment at paper scale, extrapolated to a 30-generation run.

    python benchmarks/bench_evolution.py configs/paper/reference/rotation-sexual-lamarckian.yaml --seeds 0 --generations 2 --out one.json
    python benchmarks/bench_evolution.py configs/paper/reference/*.yaml --seeds 0-1 --generations 2 --out sweep.json

Generation 0 learns the 50 initial robots, later generations 25 children each. The estimate of a full
run is t(gen 0) + 29 * (t(gen 1) - c(gen 1)) + c(gen 1), where c is the compile time within a
generation: a later generation mostly reuses compiled programs, so generation 1's compile is counted
once (and generation 0's is in t(gen 0)). Later generations may still meet a new template or bucket
and compile it (seconds each on a warm cache), which the estimate leaves out.
`estimated_full_run_s_without_compile` drops all compile time.

Every engine call (one RevDE round of one learning group: the runs that share an engine, task and
episode length) is timed and written to the JSON as it ends, with `unfinished_generation`: the
generation so far and its estimate if it finished, each learning group's missing rounds at the mean
run time (compile left out) of its measured full rounds (round 0 evaluates the 10 inherited-brain
candidates, the others 30). A group without a full round yet gets no estimate, nor does the
generation. So a sweep whose generation does not fit a time limit, or a killed benchmark, still gives
its rounds. `--deadline-s S` starts no round more than S seconds after the benchmark began.

    python benchmarks/bench_evolution.py configs/paper/reference/rotation-*.yaml \
        configs/paper/reference/navigation-*.yaml --seeds 0-1 --generations 1 --deadline-s 400 --out sweep16.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from provenance import card, warp_version  # noqa: E402
from provenance import write_json as _write  # noqa: E402

from mjxevo.config import ENGINES, load_experiment  # noqa: E402
from mjxevo.evolve.run import Sweep, engine_key, learning_group, make_engine, parse_seeds  # noqa: E402


class DeadlineReached(Exception):
    """Raised by `RoundTimer` instead of starting a round after the benchmark's deadline."""


class RoundTimer:
    """An engine that times each of its `evaluate` calls (a RevDE round) into `rounds`."""

    def __init__(self, engine, name: str, rounds: list[dict], deadline: float | None, on_round) -> None:
        self.engine, self.name, self.rounds, self.deadline, self.on_round = engine, name, rounds, deadline, on_round
        self.generation = 0

    def __getattr__(self, attr: str):  # stats, impl, close, ... of the engine
        if attr == "engine" or attr.startswith("__"):  # not set yet (copy, pickle): no recursion
            raise AttributeError(attr)
        return getattr(self.engine, attr)

    def evaluate(self, bodies, params, task, duration=None):
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise DeadlineReached
        stats = getattr(self.engine, "stats", None)
        c0 = getattr(stats, "compile_s", 0.0)
        t0 = time.perf_counter()
        res = self.engine.evaluate(bodies, params, task, duration=duration)
        wall = time.perf_counter() - t0
        compile_s = getattr(stats, "compile_s", 0.0) - c0
        group = [r for r in self.rounds if r["generation"] == self.generation and r["group"] == (self.name, task, duration)]
        self.rounds.append({
            "generation": self.generation, "group": (self.name, task, duration), "round": len(group),
            "bodies": len(bodies), "episodes": int(sum(len(p) for p in params)),
            "wall_s": wall, "compile_s": compile_s, "run_s": wall - compile_s,
        })
        print(f"[bench] generation {self.generation} {task} {duration:g} s round {len(group)}: {len(bodies)} bodies, "
              f"{self.rounds[-1]['episodes']} episodes, {wall:.1f} s ({compile_s:.1f} s compile)", flush=True)
        self.on_round()
        return res


def estimate_generation(rounds: list[dict], groups: dict[tuple, int], generation: int, other_s: float) -> dict:
    """The generation's wall time if it had finished: the rounds it ran, plus each group's missing
    rounds at the mean run time of its measured full rounds (round >= 1), plus `other_s` (the
    generation's time outside rounds so far)."""
    total, per_group = other_s, {}
    for key, expected in groups.items():
        done = [r for r in rounds if r["generation"] == generation and tuple(r["group"]) == key]
        full = [r["run_s"] for r in done if r["round"] >= 1]
        missing = expected - len(done)
        est = None if (missing and not full) else sum(r["wall_s"] for r in done) + missing * (float(np.mean(full)) if full else 0.0)
        per_group["/".join(map(str, key))] = {"rounds_measured": len(done), "rounds": expected, "estimated_s": est}
        total = None if (total is None or est is None) else total + est
    return {"estimated_wall_s": total, "groups": per_group}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("configs", nargs="+", type=Path)
    p.add_argument("--seeds", default="0")
    p.add_argument("--generations", type=int, default=2, help="generations to time (2 for an estimate)")
    p.add_argument("--engine", choices=ENGINES, default=None, help="override the configs' engine")
    p.add_argument("--deadline-s", type=float, default=None,
                   help="start no RevDE round after this many seconds; estimate the unfinished generation")
    p.add_argument("--cpu-below", type=int, default=None, help="the configs' offload.cpu_below (default: theirs)")
    p.add_argument("--cpu-group-episodes", type=int, default=None, help="the configs' offload.cpu_group_episodes (default: theirs)")
    p.add_argument("--cpu-group-share", type=float, default=None, help="the configs' offload.cpu_group_share (default: theirs)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    if a.generations < 1:
        p.error(f"--generations must be >= 1, got {a.generations}")
    if a.deadline_s is not None and a.deadline_s <= 0:
        p.error(f"--deadline-s must be > 0, got {a.deadline_s}")
    began = time.perf_counter()
    import jax
    import mujoco

    configs = [load_experiment(c) for c in a.configs]
    if a.engine:
        configs = [dataclasses.replace(c, engine=a.engine) for c in configs]
    options = {k: v for k, v in (("cpu_below", a.cpu_below), ("cpu_group_episodes", a.cpu_group_episodes),
                                 ("cpu_group_share", a.cpu_group_share)) if v is not None}
    if options:  # through the configs' offload, as a run's config would set it
        configs = [dataclasses.replace(c, offload=dataclasses.replace(c.offload, **options)) for c in configs]
    runs = [(c, s) for c in configs for s in parse_seeds(a.seeds)]
    rounds: list[dict] = []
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
        "seeds": parse_seeds(a.seeds),
        "engine": configs[0].engine,
        "deadline_s": a.deadline_s,
        "generations": [],
        "rounds": rounds,
    }
    deadline = None if a.deadline_s is None else began + a.deadline_s
    current = {"generation": 0, "t0": time.perf_counter()}

    def after_round() -> None:  # the generation so far and its estimate, on disk after every round
        g = current["generation"]
        wall = time.perf_counter() - current["t0"]
        mine = [r for r in rounds if r["generation"] == g]
        est = estimate_generation(rounds, groups, g, wall - sum(r["wall_s"] for r in mine))
        result["unfinished_generation"] = {"generation": g, "wall_s_so_far": wall, "rounds_measured": len(mine), **est}
        engine_stats()
        _write(a.out, result)

    engines: dict = {}
    for c in configs:  # one engine per (engine, physics, semantics), as Sweep makes them
        if engine_key(c) not in engines:
            engine = make_engine(c, verbose=True)
            engines[engine_key(c)] = RoundTimer(engine, f"{c.engine}#{len(engines)}", rounds, deadline, after_round)
            result.setdefault("engine_options", {})[engines[engine_key(c)].name] = {
                k: getattr(engine, k) for k in ("cpu_below", "cpu_group_episodes", "cpu_group_share", "merge_below", "merge_share", "buckets")
                if hasattr(engine, k)}
    # the learning groups of a generation (Sweep.step's) and their rounds: RoundTimer keys a round by
    # engine, task and duration, so two groups that differ only in learning settings would mix
    groups, learning = {}, {}
    for c in configs:
        ekey, task, duration, settings = learning_group(c)
        key = (engines[ekey].name, task, duration)
        if learning.setdefault(key, settings) != settings:
            p.error(f"{c.name}: learning settings differ from another config of the same engine, task and duration; "
                    "time such configs in separate benchmarks")
        groups[key] = settings.generations
    out_dir = Path(tempfile.mkdtemp(prefix="mjxevo-bench-"))
    sweep = Sweep(runs, out_dir, progress=False, verbose=True, engines=engines)
    gens = configs[0].evolution.generations
    compiled = 0.0
    times: list[float] = []

    def engine_stats() -> None:
        stats = {f"{k[0]}#{n}": dataclasses.asdict(e.stats) for n, (k, e) in enumerate(sweep.engines.items()) if hasattr(e, "stats")}
        result["engines"] = stats
        result["warp_steps_per_call"] = sorted({e.warp_steps_per_call for e in sweep.engines.values() if getattr(e, "impl", None) == "warp"})
        result["compile_s"] = sum(e["compile_s"] for e in stats.values())

    try:
        for g in range(a.generations):
            for e in engines.values():
                e.generation = g
            current.update(generation=g, t0=time.perf_counter())
            try:
                stats = sweep.step()
            except DeadlineReached:
                after_round()
                u = result["unfinished_generation"]
                s = u["estimated_wall_s"]
                print(f"deadline: generation {g} stopped after {u['wall_s_so_far']:.1f} s and {u['rounds_measured']} rounds; "
                      f"estimated {'?' if s is None else f'{s:.0f}'} s if finished; {json.dumps(u['groups'])}", flush=True)
                break
            wall = time.perf_counter() - current["t0"]
            result.pop("unfinished_generation", None)
            engine_stats()
            result["generations"].append({"generation": g, "wall_s": wall, "compile_s": result["compile_s"] - compiled, **stats})
            compiled = result["compile_s"]
            print(json.dumps(result["generations"][-1]), flush=True)
            times = [t["wall_s"] for t in result["generations"]]
            if len(times) >= 2:  # gen 0 learns 50 robots, every later one 25
                c0, c1 = (t["compile_s"] for t in result["generations"][:2])
                result["estimated_full_run_s"] = times[0] + (gens - 1) * (times[1] - c1) + c1
                result["estimated_full_run_s_without_compile"] = times[0] - c0 + (gens - 1) * (times[1] - c1)
            _write(a.out, result)  # after every generation, so a killed benchmark keeps its figures
    finally:
        _write(a.out, result)
        sweep.close()
    if not times:
        return
    if len(times) < 2:
        print(f"gen0 {times[0]:.1f} s, compile {result['compile_s']:.1f} s (time 2 generations for an estimate)")
        return
    t0, t1, compile_s = times[0], times[1], result["compile_s"]
    print(f"gen0 {t0:.1f} s, gen1 {t1:.1f} s, compile {compile_s:.1f} s -> {gens} generations ~ {result['estimated_full_run_s'] / 60:.1f} min for {len(runs)} run(s)")


if __name__ == "__main__":
    main()
