"""Steps/s of the engine against batch size, for one body in its smallest template and in the largest
template that holds it: the latency/throughput curve that decides template merging on a GPU.

    python benchmarks/bench_step.py --batches 64 512 4096 --out step.json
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
from bench_engine import _write, card, workload  # noqa: E402

from mjxevo.brain import cpg_network  # noqa: E402
from mjxevo.config import PHYSICS_PRESETS, fast_physics, semantics  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--physics", default="fast")
    p.add_argument("--task", default="rotation")
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--batches", type=int, nargs="+", default=[64, 512, 4096])
    p.add_argument("--which", nargs="+", default=["smallest", "largest"])
    p.add_argument("--body", type=int, default=0, help="index into the benchmark workload")
    p.add_argument("--max-hinges", type=int, default=12, help="template library: most hinges of a template")
    p.add_argument("--slack", type=float, default=0.34, help="template library: hinge slack of the tiered cover")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import jax
    import mujoco

    from mjxevo.sim.engine import Engine
    from mjxevo.sim.templates import TemplateLibrary

    physics = fast_physics(a.task) if a.physics == "fast" else PHYSICS_PRESETS[a.physics]
    bodies, _, _ = workload(a.body + 1, 1, 0)
    body = bodies[a.body]
    result = {"command": " ".join(sys.argv), "card": card(), "jax": jax.__version__, "mujoco": mujoco.__version__,
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "physics": dataclasses.asdict(physics), "task": a.task,
              "duration": a.duration, "library": [a.max_hinges, a.slack], "body_hinges": body.num_hinges, "rows": []}
    eng = Engine(physics=physics, semantics=semantics("reference"), buckets=tuple(a.batches), library=TemplateLibrary.build(a.max_hinges, a.slack), cache_dir=os.environ.get("MJXEVO_CACHE_DIR"))
    fits = eng.fitting(body)
    for which in a.which:
        ti = fits[0] if which == "smallest" else fits[-1]
        tpl = eng.library.templates[ti]
        for b in a.batches:
            params = np.random.default_rng(b).normal(size=(b, cpg_network(body).num_params))
            c0 = eng.stats.compile_s
            t0 = time.perf_counter()
            eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
            first = time.perf_counter() - t0
            compile_s = eng.stats.compile_s - c0
            steps0 = eng.stats.physics_steps
            t0 = time.perf_counter()
            eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
            wall = time.perf_counter() - t0
            steps = eng.stats.physics_steps - steps0
            row = {"template": ti, "which": which, "hinges": tpl.num_hinges, "geoms": tpl.num_geoms, "batch": b,
                   "compile_s": compile_s, "first_call_s": first, "wall_s": wall, "steps_per_s": steps / wall,
                   "step_latency_us": 1e6 * wall / (steps / b)}
            result["rows"].append(row)
            print(json.dumps(row), flush=True)
            _write(a.out, result)


if __name__ == "__main__":
    main()
