"""Benchmark of the batched MJX engine against CPU MuJoCo (C) on the same bodies and brains.

    python benchmarks/bench_engine.py --physics fast --runs 1 --out gen.json         # one generation
    python benchmarks/bench_engine.py --physics fast --runs 80 --out sweep.json      # a sweep's worth
    python benchmarks/bench_engine.py --physics reference --runs 1 --duration 0.4 --out ref.json
    python benchmarks/bench_engine.py --padding 4 --physics fast --out pad.json       # templates vs exact

The workload is `runs` x `bodies` random robots with at least one hinge (random initial genomes plus
0-20 mutations, as a population drifts) x `candidates` random CPG vectors each: one RevDE iteration of
one generation per run. Sim-s/s counts simulated episode seconds per wall second; steps/s counts
physics steps (of the profile's timestep) per wall second. The CPU baseline runs `--cpu-episodes` of
the same episodes with one process per core and is scaled to throughput.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from mjxevo.body import develop
from mjxevo.body import genotype as G
from mjxevo.brain import cpg_network
from mjxevo.config import PHYSICS_PRESETS, Physics, fast_physics, semantics
from mjxevo.sim.cpu_pool import process_pool

sys.path.insert(0, str(Path(__file__).parent))
from provenance import card, warp_version  # noqa: E402
from provenance import write_json as _write  # noqa: E402


def workload(num_bodies: int, candidates: int, seed: int):
    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    bodies, texts, params = [], [], []
    while len(bodies) < num_bodies:
        g = G.random_drifted_genome(rng, db, 20)
        body = develop(g)
        if body.num_hinges == 0:
            continue
        bodies.append(body)
        texts.append(G.serialize(g))
        params.append(rng.normal(size=(candidates, cpg_network(body).num_params)))
    return bodies, texts, params


def _cpu_episode(job) -> float:
    from mjxevo.sim.cpu import run_episode

    text, p, task, physics, duration = job
    t0 = time.perf_counter()
    ep = run_episode(develop(G.deserialize(text)), p, task, semantics("reference"), Physics(**physics), duration=duration)
    return time.perf_counter() - t0, float(ep.fitness)


def cpu_baseline(texts, params, task, physics, duration, episodes, workers):
    jobs, pairs = [], []
    rng = np.random.default_rng(1)
    for k in range(episodes):
        i = int(rng.integers(len(texts)))
        pairs.append((i, k % len(params[i])))
        jobs.append((texts[i], params[i][k % len(params[i])], task, dataclasses.asdict(physics), duration))
    with process_pool(workers) as pool:
        list(pool.map(_cpu_episode, jobs[:workers]))  # warm the workers (imports)
        t0 = time.perf_counter()
        out = list(pool.map(_cpu_episode, jobs, chunksize=1))
        wall = time.perf_counter() - t0
    return {"episodes": episodes, "workers": workers, "wall_s": wall, "sim_s_per_s": episodes * duration / wall,
            "mean_episode_s_one_core": float(np.mean([t for t, _ in out])),
            "pairs": pairs, "fitness": [f for _, f in out]}


def agreement(run: dict, cpu: dict) -> dict:
    """The engine's fitness against C MuJoCo's on the CPU baseline's (body, candidate) pairs, at the same
    physics: how faithfully this implementation reproduces the physics reference. Bodies the engine
    itself sent to C MuJoCo (`on_cpu`) would agree trivially, so they are left out and counted."""
    from scipy.stats import spearmanr

    on_cpu = set(run.get("on_cpu", ()))
    pairs = [(k, (i, j)) for k, (i, j) in enumerate(cpu["pairs"]) if i not in on_cpu]
    e = np.array([run["fitness"][i][j] for _, (i, j) in pairs])
    c = np.array([cpu["fitness"][k] for k, _ in pairs])
    ok = np.isfinite(e) & np.isfinite(c)
    out = {"impl": run["impl"], "pairs": int(ok.sum()), "pairs_on_cpu_left_out": len(cpu["pairs"]) - len(pairs)}
    if ok.sum() < 2:  # nothing left to compare: say so, keep the timings
        return {**out, "spearman": None, "median_abs_diff": None, "median_abs_cpu": None}
    return {**out, "spearman": float(spearmanr(e[ok], c[ok]).statistic),
            "median_abs_diff": float(np.median(np.abs(e[ok] - c[ok]))), "median_abs_cpu": float(np.median(np.abs(c[ok])))}


def engine_run(bodies, params, task, physics, duration, buckets, library, repeat=True, verbose=True, merge_below=None, impl="jax", cpu_below=None,
               cpu_group_episodes=None, cpu_group_share=None, merge_share=None):
    from mjxevo.sim.engine import Engine

    eng = Engine(physics=physics, semantics=semantics("reference"), buckets=buckets or None, library=library,
                 verbose=verbose, merge_below=merge_below, impl=impl, cpu_below=cpu_below,
                 cpu_group_episodes=cpu_group_episodes, cpu_group_share=cpu_group_share, merge_share=merge_share)
    t0 = time.perf_counter()
    try:
        res = eng.evaluate(bodies, params, task, duration=duration)
        first = time.perf_counter() - t0
        s1 = dataclasses.asdict(eng.stats)
        if repeat:  # second call: warm programs, pure run time
            eng.stats = type(eng.stats)()
            t0 = time.perf_counter()
            res = eng.evaluate(bodies, params, task, duration=duration)
            wall = time.perf_counter() - t0
        else:  # one call: its wall time less compilation
            wall = first - s1["compile_s"]
    finally:
        eng.close()
    s2 = dataclasses.asdict(eng.stats)
    groups = {}
    for ti in eng.assign(bodies, [len(p) for p in params]):
        groups[ti] = groups.get(ti, 0) + 1
    return {
        "impl": impl,
        "first_call": {"wall_s": first, **s1},
        "second_call": {"wall_s": wall, **s2},
        # with --once there was no second call: "second_call" then holds the first call's stats and its
        # wall less compile (the key is kept for the committed results' schema); this names which it is
        "timed": "second_call" if repeat else "first_call_less_compile",
        "sim_s_per_s": s2["sim_seconds"] / wall,
        "steps_per_s": s2["physics_steps"] / wall,
        "episodes_per_s": s2["episodes"] / wall,
        "padded_fraction": s2["padded_episodes"] / s2["episodes"],
        "merge_below": eng.merge_below,
        "merge_share": eng.merge_share,
        "merge_threshold": eng.merge_threshold(sum(len(p) for p in params)),
        "cpu_below": eng.cpu_below,
        "cpu_group_episodes": eng.cpu_group_episodes,
        "cpu_group_share": eng.cpu_group_share,
        "buckets": list(eng.buckets),
        "cpu_episodes": s2["cpu_episodes"],
        "on_cpu": list(res.on_cpu),  # bodies whose episodes ran on C MuJoCo (Engine.offloaded)
        "warp_steps_per_call": eng.warp_steps_per_call if impl == "warp" else None,
        "templates_used": len(groups),
        "bodies_per_template": {str(k): v for k, v in sorted(groups.items())},
        "nonfinite": s2["nonfinite"],
        "dropped": s2["dropped"],
        "fitness_mean": float(np.mean([x for f in res.fitness for x in f[np.isfinite(f)]])),
        # equal digests across processes = run-to-run deterministic on this backend
        "fitness": [[float(x) for x in f] for f in res.fitness],
        "fitness_sha256": hashlib.sha256(np.concatenate([np.asarray(f, np.float64) for f in res.fitness]).tobytes()).hexdigest(),
    }


def padding_study(bodies, task, physics, duration, n_bodies, batch, lib, impl="jax"):
    """Steps/s of a body in its template vs in an exact template (its own tree, its own geom counts)."""
    from mjxevo.sim import hinge_trees as ht
    from mjxevo.sim.engine import Engine
    from mjxevo.sim.templates import Template, TemplateLibrary

    sem = semantics("reference")
    by_template: dict[int, list] = {}
    for b in bodies:
        by_template.setdefault(lib.index_of(b), []).append(b)
    chosen = [v[0] for _, v in sorted(by_template.items(), key=lambda kv: -len(kv[1]))[:n_bodies]]
    rows = []
    for body in chosen:
        tree, order = ht.hinge_tree(body)
        import mujoco

        from mjxevo.model import mjcf

        em = mujoco.MjModel.from_xml_string(mjcf(body, sem, physics))
        slots = tuple(int(em.body_geomnum[1 if rb == -1 else 2 + rb]) for rb in order)
        exact_lib = TemplateLibrary((Template(tree, slots),), lib.max_hinges, lib.slack, 1)
        p = np.random.default_rng(0).normal(size=(batch, cpg_network(body).num_params))
        row = {"impl": impl, "hinges": body.num_hinges, "exact_geoms": int(sum(slots))}
        for name, library in (("padded", lib), ("exact", exact_lib)):
            eng = Engine(physics=physics, semantics=sem, library=library, buckets=(batch,), impl=impl,
                         cpu_below=0, cpu_group_episodes=0)  # one body: the engine's own time, not C MuJoCo's
            eng.evaluate([body], [p], task, duration=duration)
            eng.stats = type(eng.stats)()
            t0 = time.perf_counter()
            eng.evaluate([body], [p], task, duration=duration)
            wall = time.perf_counter() - t0
            row[f"{name}_steps_per_s"] = eng.stats.physics_steps / wall
            if name == "padded":
                tpl = lib.templates[eng.placement(body).template]
                row["template_hinges"], row["template_geoms"] = tpl.num_hinges, tpl.num_geoms
        row["overhead"] = row["exact_steps_per_s"] / row["padded_steps_per_s"] - 1
        rows.append(row)
        print(f"padding: {row}", flush=True)
    return rows


def per_template_study(bodies, params, task, physics, duration, library, impl, cpu_workers):
    """Each template group of the call on its own: its engine time (second call) and, for groups of
    fewer than 256 episodes, C MuJoCo's time for the same episodes. A call runs its groups one after
    another, so this is where a round's time goes."""
    from mjxevo.sim.cpu_engine import CpuEngine
    from mjxevo.sim.engine import Engine

    eng = Engine(physics=physics, semantics=semantics("reference"), library=library, impl=impl)
    groups: dict[int, list[int]] = {}
    for i, ti in enumerate(eng.assign(bodies, [len(p) for p in params])):
        groups.setdefault(ti, []).append(i)
    rows = []
    with CpuEngine(physics, semantics("reference"), workers=cpu_workers) as cpu:
        for ti, idx in sorted(groups.items()):
            bs, ps = [bodies[i] for i in idx], [params[i] for i in idx]
            tpl = library.templates[ti]
            row = {"template": ti, "hinges": tpl.num_hinges, "geoms": tpl.num_geoms, "bodies": len(idx), "episodes": sum(len(p) for p in ps)}
            for attempt in ("first", "second"):
                t0 = time.perf_counter()
                eng.evaluate(bs, ps, task, duration=duration, templates=[ti] * len(idx))
                row[f"engine_{attempt}_s"] = time.perf_counter() - t0
            if row["episodes"] < 256:
                cpu.evaluate(bs[:1] * cpu.workers, [ps[0][:1]] * cpu.workers, task, duration=0.4)  # start every worker
                t0 = time.perf_counter()
                cpu.evaluate(bs, ps, task, duration=duration)
                row["cpu_s"] = time.perf_counter() - t0
            rows.append(row)
            print(f"per-template: {row}", flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--physics", choices=sorted(PHYSICS_PRESETS) + ["fast"], default="fast", help="preset; fast = the task's fast default")
    p.add_argument("--task", choices=["rotation", "navigation"], default="rotation")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--bodies", type=int, default=25)
    p.add_argument("--candidates", type=int, default=30)
    p.add_argument("--duration", type=float, default=None, help="episode seconds (default: the task's reference duration)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--buckets", type=int, nargs="*", default=None)
    p.add_argument("--bucket-sets", nargs="*", choices=["jax", "warp", "warp8k", "warp16k", "warp32k"], default=None,
                   help="time the engine's bucket sets in turn: engine.DEFAULT_BUCKETS (jax), WARP_BUCKETS (warp: up to 32,768 "
                        "since session 33; warp32k is the same set), the Warp buckets up to 8,192 (warp8k, the default "
                        "up to session 26) and up to 16,384 (warp16k, sessions 27-32); overrides --buckets")
    p.add_argument("--cpu-episodes", type=int, default=0, help="CPU MuJoCo baseline episodes (0: skip)")
    p.add_argument("--cpu-workers", type=int, default=os.cpu_count())
    p.add_argument("--padding", type=int, default=0, help="padding study on this many bodies (0: skip)")
    p.add_argument("--padding-batch", type=int, default=2048)
    p.add_argument("--no-engine", action="store_true")
    p.add_argument("--per-template", action="store_true", help="time each template group of the call on its own (and small ones on C MuJoCo)")
    p.add_argument("--merge-below", type=int, nargs="*", default=[None], help="engine merge_below values to time, in turn (default: the engine's)")
    p.add_argument("--merge-share", type=float, nargs="*", default=[None],
                   help="engine merge_share values to time, in turn (default: the engine's; 0: merge below merge_below only)")
    p.add_argument("--impl", nargs="+", default=["jax"], choices=["jax", "warp"], help="MJX implementations to time, in turn")
    p.add_argument("--cpu-below", type=int, nargs="*", default=[None], help="engine cpu_below values to time, in turn (default: the engine's)")
    p.add_argument("--cpu-group-episodes", type=int, nargs="*", default=[None],
                   help="engine cpu_group_episodes values to time, in turn (default: the engine's)")
    p.add_argument("--cpu-group-share", type=float, nargs="*", default=[None],
                   help="engine cpu_group_share values to time, in turn (default: the engine's)")
    p.add_argument("--once", action="store_true", help="one engine call (throughput from its wall time less compile time)")
    p.add_argument("--max-hinges", type=int, default=None, help="template library: most hinges of a template (default: the engine's for the backend)")
    p.add_argument("--slack", type=float, default=None, help="template library: hinge slack of the tiered cover")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import jax
    import mujoco

    physics = fast_physics(a.task) if a.physics == "fast" else PHYSICS_PRESETS[a.physics]
    duration = a.duration or semantics("reference").duration(a.task)
    t0 = time.perf_counter()
    bodies, texts, params = workload(a.runs * a.bodies, a.candidates, a.seed)
    from mjxevo.sim.engine import default_library
    from mjxevo.sim.templates import TemplateLibrary

    library = TemplateLibrary.build(a.max_hinges, a.slack if a.slack is not None else 0.34) if a.max_hinges else default_library()
    result = {
        "command": " ".join(sys.argv),
        "card": card(),
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "mujoco": mujoco.__version__,
        "warp": warp_version(),
        "host_cpus": os.cpu_count(),
        "python": platform.python_version(),
        "physics_preset": a.physics,
        "library": {"max_hinges": library.max_hinges, "slack": library.slack, "templates": len(library.templates), "tight": library.num_tight},
        "physics": dataclasses.asdict(physics),
        "task": a.task,
        "duration": duration,
        "runs": a.runs,
        "bodies": len(bodies),
        "candidates": a.candidates,
        "episodes": len(bodies) * a.candidates,
        "workload_build_s": time.perf_counter() - t0,
        # the bodies' genome texts: equal digests = the same workload on another machine
        "workload_sha256": hashlib.sha256("\n".join(texts).encode()).hexdigest(),
    }
    print(json.dumps({k: v for k, v in result.items() if k != "physics"}), flush=True)
    if not a.no_engine:
        runs = []
        from mjxevo.sim.engine import DEFAULT_BUCKETS, WARP_BUCKETS

        warp8k = tuple(b for b in WARP_BUCKETS if b <= 8192)  # the engine's Warp buckets up to session 26
        warp16k = tuple(b for b in WARP_BUCKETS if b <= 16384)  # sessions 27-32
        named = {"jax": DEFAULT_BUCKETS, "warp": WARP_BUCKETS, "warp8k": warp8k, "warp16k": warp16k,
                 "warp32k": WARP_BUCKETS}  # warp32k: this set's name before it became the default (session 33)
        sets = [(n, named[n]) for n in a.bucket_sets] if a.bucket_sets else [(None, a.buckets)]
        settings = itertools.product(a.impl, sets, a.merge_below, a.merge_share, a.cpu_below, a.cpu_group_episodes, a.cpu_group_share)
        for impl, (bn, bs), mb, ms, cb, cg, sh in settings:
            runs.append({"bucket_set": bn, **engine_run(bodies, params, a.task, physics, duration, bs, library, repeat=not a.once,
                                                        merge_below=mb, impl=impl, cpu_below=cb, cpu_group_episodes=cg,
                                                        cpu_group_share=sh, merge_share=ms)})
            print("engine:", json.dumps({k: v for k, v in runs[-1].items() if k != "fitness"}), flush=True)
            _write(a.out, {**result, "engine_runs": runs})
        result["engine_runs"] = runs
        best = max(runs, key=lambda r: r["sim_s_per_s"])  # its fitness stays in engine_runs only
        result["engine"] = {k: v for k, v in best.items() if k != "fitness"}
    if a.per_template:
        result["per_template"] = per_template_study(bodies, params, a.task, physics, duration, library, a.impl[0], a.cpu_workers)
        _write(a.out, result)
    if a.cpu_episodes:
        result["cpu"] = cpu_baseline(texts, params, a.task, physics, duration, a.cpu_episodes, a.cpu_workers)
        print("cpu:", json.dumps({k: v for k, v in result["cpu"].items() if k not in ("pairs", "fitness")}), flush=True)
        if "engine_runs" in result:
            result["agreement_with_cpu"] = [agreement(r, result["cpu"]) for r in result["engine_runs"]]
    _write(a.out, result)
    if a.padding:
        result["padding"] = [r for impl in a.impl for r in padding_study(bodies, a.task, physics, duration, a.padding, a.padding_batch, library, impl)]
    if "engine" in result and "cpu" in result:
        result["speedup_vs_cpu"] = result["engine"]["sim_s_per_s"] / result["cpu"]["sim_s_per_s"]
    _write(a.out, result)
    print("\n| measure | value |\n|---|---|")
    runs = result.get("engine_runs", [])
    for r in runs if len(runs) > 1 else []:
        label = f" buckets={r['bucket_set']}" if r["bucket_set"] else ""
        print(f"| engine {r['impl']}{label} merge_below={r['merge_below']} merge_share={r['merge_share']}: sim-s/s, templates | {r['sim_s_per_s']:.0f}, {r['templates_used']} |")
    if "engine" in result:
        e = result["engine"]
        print(f"| engine sim-s/s | {e['sim_s_per_s']:.0f} |\n| engine steps/s | {e['steps_per_s']:.3g} |\n| engine episodes/s | {e['episodes_per_s']:.1f} |")
        print(f"| compile (first call) s | {e['first_call']['compile_s']:.1f} ({e['first_call']['programs']} programs) |\n| templates used | {e['templates_used']} |")
    if "cpu" in result:
        print(f"| CPU MuJoCo sim-s/s ({result['cpu']['workers']} procs) | {result['cpu']['sim_s_per_s']:.0f} |")
    if "speedup_vs_cpu" in result:
        print(f"| engine / CPU | {result['speedup_vs_cpu']:.2f}x |")
    for g in result.get("agreement_with_cpu", []):
        value = "-" if g["spearman"] is None else f"{g['spearman']:.3f}, {g['median_abs_diff']:.3g}"
        print(f"| {g['impl']} vs C MuJoCo fitness ({g['pairs']} pairs, {g['pairs_on_cpu_left_out']} on C MuJoCo left out): Spearman, median abs diff | {value} |")
    for r in result.get("padding", []):
        print(f"| padding ({r['impl']}) {r['hinges']}h -> {r['template_hinges']}h, {r['exact_geoms']} -> {r['template_geoms']} geoms | {100 * r['overhead']:.0f}% |")


if __name__ == "__main__":
    main()
