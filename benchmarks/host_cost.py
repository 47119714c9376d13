"""What each template group of a round would cost on C MuJoCo worker processes beside the GPU.

A GPU runs a call's template groups one after another, so a small group is a chain of its own
(`Engine.offloaded`). This times one episode of every body of `bench_engine.py`'s workload on C
MuJoCo, in this process on one core (the model compiled from its MJCF, as a worker does), groups
the bodies as the GPU engine would, and gives each group's host time on `--workers` processes spread
evenly, which groups each `cpu_group_episodes` value sends there and when they would finish as the
engine cuts and hands out their jobs (`cpu_pool.job_rows`; also at one job per worker, the cut
before session 28). Host only: no GPU, no JAX program.

    python benchmarks/host_cost.py --task navigation --runs 24 --duration 4 \\
        --cpu-group-episodes 512 1536 2560 --out benchmarks/results/host_cost_navigation_24_cpu.json
    python benchmarks/host_cost.py --task navigation --runs 40 --duration 1 --cpu-group-share 0.1 \\
        --cpu-group-episodes 512 1536 2560 --out benchmarks/results/host_cost_navigation_40_share_cpu.json

Files before session 34 grouped without `merge_share` and without moving a group's bodies apart
(`templates.merge_groups`); `--merge-share 0` keeps the share out, not the moves.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_engine import workload  # noqa: E402
from provenance import provenance  # noqa: E402
from provenance import write_json as _write  # noqa: E402

from mjxevo.config import fast_physics, semantics  # noqa: E402
from mjxevo.sim import cpu_pool  # noqa: E402
from mjxevo.sim.cpu import run_episode  # noqa: E402
from mjxevo.sim.engine import DEFAULT_GPU_MERGE_BELOW, DEFAULT_GPU_MERGE_SHARE, GPU_LIBRARY, Engine, template_groups  # noqa: E402
from mjxevo.sim.templates import TemplateLibrary  # noqa: E402


def makespan(bodies: list[int], episodes: list[int], seconds: np.ndarray, workers: int, jobs_per_worker: int) -> float:
    """When the last of these bodies' episodes would finish on `workers` processes: the jobs that
    `cpu_pool.job_rows` cuts, handed out in order to the first free worker, as a process pool does."""
    free = [0.0] * workers
    for k, rows in cpu_pool.job_rows(episodes, workers, jobs_per_worker):
        w = int(np.argmin(free))
        free[w] += seconds[bodies[k]] * (rows.stop - rows.start)
    return max(free) if bodies else 0.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=["rotation", "navigation"], default="navigation")
    p.add_argument("--runs", type=int, default=24)
    p.add_argument("--bodies", type=int, default=25)
    p.add_argument("--candidates", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="workload seed (bench_engine.py's)")
    p.add_argument("--duration", type=float, default=4.0, help="episode seconds (both sides scale with it)")
    p.add_argument("--workers", type=int, default=15, help="C MuJoCo worker processes (a 16-core GPU host: 15)")
    p.add_argument("--cpu-below", type=int, default=4)
    p.add_argument("--cpu-group-episodes", type=int, nargs="+", default=[512, 1536, 2560])
    p.add_argument("--cpu-group-share", type=float, default=0.0,
                   help="the engine's cpu_group_share beside each --cpu-group-episodes (GPU default since session 30: 0.1)")
    p.add_argument("--merge-share", type=float, default=DEFAULT_GPU_MERGE_SHARE,
                   help="the engine's merge_share (GPU default since session 34: 0.1; 0: merge_below alone)")
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    if a.workers < 1 or a.duration <= 0:
        p.error("--workers must be at least 1 and --duration positive")
    bodies, _, params = workload(a.runs * a.bodies, a.candidates, a.seed)
    physics, sem = fast_physics(a.task), semantics("reference")
    engine = Engine(physics=physics, semantics=sem, library=TemplateLibrary.build(*GPU_LIBRARY), cache_dir=False,
                    merge_below=DEFAULT_GPU_MERGE_BELOW, cpu_below=a.cpu_below, cpu_group_episodes=0,
                    cpu_group_share=a.cpu_group_share, merge_share=a.merge_share)  # the GPU's grouping
    episodes = [len(x) for x in params]
    choice = engine.assign(bodies, episodes)
    seconds = np.empty(len(bodies))
    t_all = time.perf_counter()
    for i, (body, p_body) in enumerate(zip(bodies, params)):
        t0 = time.perf_counter()
        run_episode(body, p_body[0], a.task, sem, physics, a.duration, model_xml=engine.mjcf(body))
        seconds[i] = time.perf_counter() - t0
        if (i + 1) % 100 == 0:
            print(f"{i + 1}/{len(bodies)} bodies timed, {time.perf_counter() - t_all:.0f} s", flush=True)
    groups = template_groups(choice, episodes)
    rows = []
    for t, eps in sorted(groups.items()):
        members = sorted({i for i, _ in eps})
        core_s = float(sum(seconds[i] * episodes[i] for i in members))
        rows.append({"template": t, "hinges": engine.library.templates[t].num_hinges,
                     "geoms": engine.library.templates[t].num_geoms, "bodies": len(members), "episodes": len(eps),
                     "episode_s_mean": float(np.mean(seconds[members])), "core_s": core_s,
                     "host_s": core_s / a.workers})
        r = rows[-1]
        print(f"template {t} ({r['hinges']} hinges, {r['geoms']} geoms): {r['bodies']} bodies, {r['episodes']} episodes, "
              f"{r['episode_s_mean'] * 1e3:.1f} ms an episode, {r['host_s']:.1f} s on {a.workers} workers", flush=True)
    by_template = {r["template"]: r for r in rows}
    rules = []
    for cg in a.cpu_group_episodes:
        engine.cpu_group_episodes = cg
        off = engine.offloaded(groups)
        on_cpu = sorted({i for t in off for i, _ in groups[t]})
        counts = [episodes[i] for i in on_cpu]
        host = {jpw: makespan(on_cpu, counts, seconds, a.workers, jpw) for jpw in (1, cpu_pool.JOBS_PER_WORKER)}
        rules.append({"cpu_group_episodes": cg, "cpu_group_share": a.cpu_group_share,
                      "budget": engine.offload_budget(sum(episodes)), "offloaded": sorted(off),
                      "host_s": host[cpu_pool.JOBS_PER_WORKER], "host_s_one_job_per_worker": host[1],
                      "host_s_even": sum(by_template[t]["host_s"] for t in off),
                      "episodes": sum(by_template[t]["episodes"] for t in off)})
        r = rules[-1]
        print(f"cpu_group_episodes {cg} (share {a.cpu_group_share:g}, budget {r['budget']}): templates {sorted(off)} on C MuJoCo, {r['episodes']} episodes, on {a.workers} "
              f"workers {r['host_s']:.1f} s ({r['host_s_one_job_per_worker']:.1f} s in jobs of total/workers as "
              f"before session 28, {r['host_s_even']:.1f} s spread evenly)", flush=True)
    if a.out:
        _write(a.out, {**provenance(), "task": a.task, "runs": a.runs, "bodies": len(bodies), "candidates": a.candidates,
                       "seed": a.seed, "duration": a.duration, "workers": a.workers, "cpu_below": a.cpu_below,
                       "merge_share": a.merge_share, "merge_threshold": engine.merge_threshold(sum(episodes)),
                       "timed": "one episode per body, one core, in process, model compiled from its MJCF",
                       "groups": rows, "rules": rules,
                       "body_seconds": [{"template": int(t), "seconds": float(x)} for t, x in zip(choice, seconds)]})


if __name__ == "__main__":
    main()
