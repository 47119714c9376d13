"""Kernel launches in one MuJoCo Warp physics step of each GPU-library template, counted on the CPU.

    python benchmarks/warp_launches.py --task rotation --templates 0 1 2 3 --out benchmarks/results/warp_launches_cpu.json

A latency-bound step (a RevDE round's batch on a GPU) costs about (graph nodes) x (time per node),
so this says how far below its ~0.6-0.9 ms a step could go without changing MuJoCo Warp.
`wp.launch` (and `launch_tiled`, through warp's own `launch`), array memsets (`zero_`, `fill_`) and
`wp.copy` are replaced by counters, so no kernel is compiled or run; a CUDA-graph loop
(`wp.capture_while`, the solver's iterations) and a conditional (`wp.capture_if`) run their body
once, and the body's launches are reported per iteration (its memsets are counted once). Launches of
zero-size kernels (flex, cameras, lights: none in these models) are left out, as `warp.launch`
launches nothing for them, and listed apart.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import pkgutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance  # noqa: E402
from provenance import write_json as _write  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="rotation", choices=["rotation", "navigation"])
    p.add_argument("--templates", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import warp as wp
    from mujoco.mjx.third_party import mujoco_warp as mjw
    from mujoco.mjx.third_party.mujoco_warp import _src

    from mjxevo.config import fast_physics, semantics
    from mjxevo.sim.engine import GPU_LIBRARY, MAX_FLOOR_CONTACTS, Engine
    from mjxevo.sim.rollout import warp_njmax
    from mjxevo.sim.templates import TemplateLibrary

    counts: collections.Counter = collections.Counter()
    in_loops = {"n": 0}

    skipped = collections.Counter()

    def launch(kernel, dim=None, *args, **kwargs):
        name = getattr(kernel, "key", None) or str(kernel)
        size = int(np.prod(dim)) if dim is not None else 1
        (counts if size > 0 else skipped)[name] += 1  # warp.launch skips a zero-size grid

    def capture_while(condition, while_body, **kwargs):
        n0 = sum(counts.values())
        while_body(**kwargs)
        in_loops["n"] += sum(counts.values()) - n0

    def capture_if(condition, on_true=None, on_false=None, **kwargs):
        if on_true is not None:
            on_true(**kwargs)

    memory = collections.Counter()  # memsets and copies: graph nodes too

    def counted(name):
        def op(*args, **kwargs):
            memory[name] += 1
        return op

    for info in pkgutil.iter_modules(_src.__path__):  # every MuJoCo Warp module's `wp` is warp itself
        importlib.import_module(f"{_src.__name__}.{info.name}")
    from warp._src import context

    # wp.launch_tiled calls context.launch, not wp.launch
    wp.launch = context.launch = launch
    wp.capture_while, wp.capture_if = capture_while, capture_if
    wp.array.zero_, wp.array.fill_ = counted("zero_"), counted("fill_")
    wp.copy = context.copy = counted("copy")

    physics = fast_physics(a.task)
    engine = Engine(physics=physics, semantics=semantics("reference"), impl="jax", library=TemplateLibrary.build(*GPU_LIBRARY))
    result = {**provenance(), "nworld": 1, "task": a.task,
              "library": list(GPU_LIBRARY), "rows": []}
    for ti in a.templates:
        tpl = engine.library.templates[ti]
        mjm = engine.template_model(ti)
        m = mjw.put_model(mjm)
        # the rollouts' room (rollout.warp_data): 4 rows a contact, 2 a joint
        d = mjw.make_data(mjm, nworld=1, nconmax=MAX_FLOOR_CONTACTS, njmax=warp_njmax(mjm, MAX_FLOOR_CONTACTS))
        counts.clear()
        skipped.clear()
        memory.clear()
        in_loops["n"] = 0
        mjw.step(m, d)
        total = sum(counts.values())
        row = {"template": ti, "hinges": tpl.num_hinges, "geoms": tpl.num_geoms, "tree_levels": len(m.body_tree),
               "solver_iterations": int(mjm.opt.iterations), "launches_outside_solver_loop": total - in_loops["n"],
               "launches_per_solver_iteration": in_loops["n"],
               "launches_per_step_at_max_iterations": total - in_loops["n"] + int(mjm.opt.iterations) * in_loops["n"],
               "memsets_and_copies_per_step": sum(memory.values()), "memory_ops": dict(memory),
               "top": counts.most_common(12), "zero_size_skipped": sorted(skipped)}
        result["rows"].append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "top"}), flush=True)
    _write(a.out, result)


if __name__ == "__main__":
    main()
