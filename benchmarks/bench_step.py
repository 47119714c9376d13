"""Steps/s of the engine against batch size, for one body in its smallest template and in the largest
template that holds it: the latency/throughput curve that decides template merging on a GPU.

    python benchmarks/bench_step.py --batches 64 512 4096 --out step.json
    python benchmarks/bench_step.py --templates 1 --max-hinges 20 --slack 10 --mcp 0 64 --batches 1024 --out cap.json

`--mcp` times each batch under several `max_contact_points` caps (0: none), the fast profile's
contact-cap decision; `--templates` names library templates instead of `--which`. `--start-at`
holds each timed call until a wall-clock time (after its untimed first call), so that processes
started together time the same seconds: whether two latency-bound chains in two processes on one GPU
overlap (`gpu_suite.sh` step `warp_two_procs`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_engine import workload  # noqa: E402
from provenance import card, warp_version  # noqa: E402
from provenance import write_json as _write  # noqa: E402

from mjxevo.brain import cpg_network  # noqa: E402
from mjxevo.config import PHYSICS_PRESETS, fast_physics, semantics  # noqa: E402
from mjxevo.sim.rollout import scan_plan, segments  # noqa: E402
from mjxevo.sim.timing import episode_schedule  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--physics", default="fast")
    p.add_argument("--task", default="rotation")
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--batches", type=int, nargs="+", default=[64, 512, 4096])
    p.add_argument("--which", nargs="+", default=["smallest", "largest"])
    p.add_argument("--templates", type=int, nargs="*", default=None, help="library template indices (default: --which for the body)")
    p.add_argument("--mcp", type=int, nargs="+", default=[-1], help="max_contact_points caps to time (0: none; -1: the profile's)")
    p.add_argument("--body", type=int, default=0, help="index into the benchmark workload")
    p.add_argument("--max-hinges", type=int, default=12, help="template library: most hinges of a template")
    p.add_argument("--slack", type=float, default=0.34, help="template library: hinge slack of the tiered cover")
    p.add_argument("--impl", nargs="+", default=["jax"], choices=["jax", "warp"], help="MJX implementations to time, in turn")
    p.add_argument("--start-at", type=float, default=None,
                   help="Unix time before which no timed call starts (the row records how long it waited, or how late it was)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import jax
    import mujoco

    from mjxevo.sim.engine import Engine
    from mjxevo.sim.templates import TemplateLibrary, node_boxes

    base = fast_physics(a.task) if a.physics == "fast" else PHYSICS_PRESETS[a.physics]
    bodies, _, _ = workload(a.body + 1, 1, 0)
    body = bodies[a.body]
    result = {"command": " ".join(sys.argv), "card": card(), "jax": jax.__version__, "mujoco": mujoco.__version__, "warp": warp_version(),
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "physics": dataclasses.asdict(base), "task": a.task,
              "duration": a.duration, "library": [a.max_hinges, a.slack], "body_hinges": body.num_hinges, "rows": []}
    library = TemplateLibrary.build(a.max_hinges, a.slack)
    tree, _, boxes = node_boxes(body)
    fits = library.fitting(tree, boxes)
    chosen = [(t, "given") for t in a.templates] if a.templates else [(fits[0] if w == "smallest" else fits[-1], w) for w in a.which]
    captures = warp_capture_counter() if "warp" in a.impl else None
    for impl, mcp in [(i, m) for i in a.impl for m in a.mcp]:
        physics = base if mcp < 0 else dataclasses.replace(base, max_contact_points=mcp or None)
        eng = Engine(physics=physics, semantics=semantics("reference"), buckets=tuple(a.batches), library=library,
                     impl=impl)
        for ti, which in chosen:
            tpl = eng.library.templates[ti]
            for b in a.batches:
                params = np.random.default_rng(b).normal(size=(b, cpg_network(body).num_params))
                c0 = eng.stats.compile_s
                t0 = time.perf_counter()
                eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
                first = time.perf_counter() - t0
                compile_s = eng.stats.compile_s - c0
                steps0 = eng.stats.physics_steps
                n_captures = captures["n"] if captures else 0
                waited = a.start_at - time.time() if a.start_at is not None else None
                if waited is not None and waited > 0:
                    time.sleep(waited)
                started = time.time()
                t0 = time.perf_counter()
                res = eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
                wall = time.perf_counter() - t0
                steps = eng.stats.physics_steps - steps0
                row = {"impl": impl, "template": ti, "which": which, "hinges": tpl.num_hinges, "geoms": tpl.num_geoms, "batch": b,
                       "max_contact_points": physics.max_contact_points, "compile_s": compile_s, "first_call_s": first,
                       "wall_s": wall, "started_unix": started, "ended_unix": started + wall,
                       "start_wait_s": waited,  # < 0: this call came that late to --start-at
                       "steps_per_s": steps / wall, "step_latency_us": 1e6 * wall / (steps / b),
                       "fitness_mean": float(np.mean(res.fitness[0])), "fitness_head": [float(x) for x in res.fitness[0][:8]],
                       "dropped": eng.stats.dropped, "warp_steps_per_call": eng.warp_steps_per_call if impl == "warp" else None,
                       "warp_graph_mode": os.environ.get("MJXEVO_WARP_GRAPH_MODE", "WARP") if impl == "warp" else None,
                       "warp_tick_runs": eng.warp_tick_runs if impl == "warp" else None,
                       # the episode's tick scans (rollout.scan_plan: 1 also where the runs would exceed MAX_TICK_RUNS)
                       "warp_tick_scans": len(scan_plan(segments(episode_schedule(a.duration, physics.timestep)), eng.warp_tick_runs))
                       if impl == "warp" else None,
                       # CUDA graphs Warp captured during the timed call (0 once every call's graph is cached)
                       "warp_graph_captures": captures["n"] - n_captures if captures and impl == "warp" else None}
                result["rows"].append(row)
                print(json.dumps(row), flush=True)
                _write(a.out, result)


def warp_capture_counter() -> dict:
    """Count Warp's graph captures (`wp.ScopedCapture`, which its JAX FFI opens for every call whose
    buffers it has no cached graph for)."""
    import warp as wp

    counter = {"n": 0}
    enter = wp.ScopedCapture.__enter__

    def counting(self):
        counter["n"] += 1
        return enter(self)

    wp.ScopedCapture.__enter__ = counting
    return counter


if __name__ == "__main__":
    main()
