"""Where a GPU physics step spends its time: a JAX profiler trace of the engine, GPU kernel time summed by
MJX pipeline stage, and how busy the GPU is (kernel time over wall time).

    python benchmarks/profile_step.py --body 9 --templates 1 --max-hinges 12 --slack 0.34 --batch 4096 --out prof.json

MJX names only some stages (`fwd_position`, `solve`, ...); the finer ones (kinematics, collision,
make_constraint, ...) get a `jax.named_scope` here, in this process only. A kernel's trace event names
only its HLO instruction (`hlo_op`, e.g. `input_reduce_fusion.1`), so the stage is read from that
instruction's `op_name` metadata (JAX's name stack) in the compiled program's HLO text. Without a GPU
(a check of the attribution, not a profile) XLA's CPU thunks stand in for kernels; they nest, so their
times overlap. Writes the summary to `--out` and the Perfetto traces next to it
(`<out stem>_traces/`).
"""

from __future__ import annotations

import argparse
import collections
import functools
import gzip
import json
import os
import re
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

# (module, function) pairs of MJX's step that get a scope of their own name
SCOPED = {
    "smooth": ["kinematics", "com_pos", "crb", "factor_m", "transmission", "com_vel", "rne", "solve_m"],
    "collision_driver": ["collision"],
    "constraint": ["make_constraint"],
    "passive": ["passive"],
}
STAGES = ["kinematics", "com_pos", "crb", "factor_m", "collision", "make_constraint", "transmission", "com_vel", "passive",
          "rne", "fwd_velocity", "fwd_actuation", "solve_m", "fwd_acceleration", "solve", "fwd_position", "implicit",
          "rungekutta4", "euler", "forward", "step"]


def add_scopes() -> None:
    import jax
    from mujoco.mjx._src import collision_driver, constraint, passive, smooth

    mods = {"smooth": smooth, "collision_driver": collision_driver, "constraint": constraint, "passive": passive}
    for mod, names in SCOPED.items():
        for name in names:
            fn = getattr(mods[mod], name)

            def scoped(*a, _fn=fn, _name=name, **k):
                with jax.named_scope(_name):
                    return _fn(*a, **k)

            setattr(mods[mod], name, functools.wraps(fn)(scoped))


def stage_of(text: str) -> str:
    parts = [p.split("(")[0] for p in text.replace(":", "/").split("/")]
    for p in reversed(parts):
        if p in STAGES:
            return p
    return "other"


_INSTRUCTION = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=.*?metadata=\{[^}]*op_name="([^"]*)"', re.M)


def op_names(hlo_texts: list[str]) -> dict[str, str]:
    """HLO instruction name -> its `op_name` metadata, over compiled modules. GPU kernels are named
    after their fusion with dots as underscores, so both spellings are keys."""
    out: dict[str, str] = {}
    for text in hlo_texts:
        for name, op in _INSTRUCTION.findall(text):
            out.setdefault(name, op)
            out.setdefault(name.replace(".", "_"), op)
    return out


def summarize(trace_dir: Path, wall_s: float, steps: int, names: dict[str, str] | None = None) -> dict:
    paths = sorted(trace_dir.rglob("perfetto_trace.json.gz"))
    if not paths:
        return {"error": f"no perfetto trace under {trace_dir}"}
    data = json.load(gzip.open(paths[-1]))
    events = data["traceEvents"] if isinstance(data, dict) else data
    procs = {e["pid"]: e.get("args", {}).get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    names = names or {}
    gpu = {pid for pid, name in procs.items() if "GPU" in name or "device" in name.lower()}
    kernels = [e for e in events if e.get("ph") == "X" and e.get("pid") in gpu and "dur" in e]
    source = "gpu kernels"
    if not kernels:  # no GPU: XLA's CPU thunks, to check the attribution
        kernels = [e for e in events if e.get("ph") == "X" and "hlo_op" in (e.get("args") or {}) and "dur" in e]
        source = "cpu thunks (nested, times overlap)"
    arg_keys = collections.Counter(k for e in kernels for k in (e.get("args") or {}))
    by_stage: dict[str, float] = collections.Counter()
    by_name: dict[str, float] = collections.Counter()
    count: dict[str, int] = collections.Counter()
    spans = []
    attributed = 0
    for e in kernels:
        args = e.get("args") or {}
        op = names.get(str(args.get("hlo_op", ""))) or names.get(e["name"], "")
        attributed += bool(op)
        text = " ".join(str(args.get(k, "")) for k in ("tf_op", "long_name", "name")) + " " + op
        st = stage_of(text)
        by_stage[st] += e["dur"]
        count[st] += 1
        by_name[e["name"][:80]] += e["dur"]
        spans.append((e["ts"], e["ts"] + e["dur"]))
    busy = 0.0
    end = -np.inf
    for s, t in sorted(spans):  # union of kernel intervals (streams may overlap)
        if t > end:
            busy += t - max(s, end)
            end = t
    total = sum(by_stage.values())
    return {
        "trace": str(paths[-1]),
        "events": source,
        "attributed_fraction": attributed / max(len(kernels), 1),
        "gpu_processes": [procs[p] for p in gpu],
        "kernels": len(kernels),
        "kernels_per_step": len(kernels) / max(steps, 1),
        "kernel_time_s": total * 1e-6,
        "gpu_busy_s": busy * 1e-6,
        "wall_s": wall_s,
        "gpu_busy_fraction": busy * 1e-6 / wall_s if wall_s else None,
        "by_stage_fraction": {k: v / total for k, v in sorted(by_stage.items(), key=lambda kv: -kv[1])} if total else {},
        "by_stage_kernels_per_step": {k: v / max(steps, 1) for k, v in sorted(count.items(), key=lambda kv: -kv[1])},
        "top_kernels_us": dict(sorted(by_name.items(), key=lambda kv: -kv[1])[:25]),
        "kernel_arg_keys": dict(arg_keys.most_common(20)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--physics", default="fast")
    p.add_argument("--task", default="rotation")
    p.add_argument("--duration", type=float, default=0.4)
    p.add_argument("--batch", type=int, nargs="+", default=[4096])
    p.add_argument("--body", type=int, default=9, help="index into the benchmark workload")
    p.add_argument("--templates", type=int, default=None, help="library template index (default: the body's smallest)")
    p.add_argument("--max-hinges", type=int, default=12)
    p.add_argument("--slack", type=float, default=0.34)
    p.add_argument("--impl", choices=["jax", "warp"], default="jax",
                   help="MJX implementation; warp: its kernels are named by Warp (top_kernels_us), and with "
                        "MJXEVO_WARP_GRAPH_MODE=NONE they are traced one by one instead of as CUDA graphs")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    add_scopes()
    import jax
    import mujoco

    from mjxevo.sim.engine import Engine
    from mjxevo.sim.templates import TemplateLibrary

    a.out.parent.mkdir(parents=True, exist_ok=True)
    physics = fast_physics(a.task) if a.physics == "fast" else PHYSICS_PRESETS[a.physics]
    bodies, _, _ = workload(a.body + 1, 1, 0)
    body = bodies[a.body]
    library = TemplateLibrary.build(a.max_hinges, a.slack)
    ti = a.templates if a.templates is not None else library.index_of(body)
    tpl = library.templates[ti]
    result = {"command": " ".join(sys.argv), "card": card(), "jax": jax.__version__, "mujoco": mujoco.__version__, "warp": warp_version(),
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "impl": a.impl,
              "warp_graph_mode": os.environ.get("MJXEVO_WARP_GRAPH_MODE"), "task": a.task, "physics": a.physics, "duration": a.duration,
              "template": ti, "template_hinges": tpl.num_hinges, "template_geoms": tpl.num_geoms, "body_hinges": body.num_hinges, "rows": []}
    eng = Engine(physics=physics, semantics=semantics("reference"), buckets=tuple(sorted(a.batch)), library=library,
                 cache_dir=False, impl=a.impl)  # no cached trace: it would lack the scopes added here
    for b in a.batch:
        params = np.random.default_rng(b).normal(size=(b, cpg_network(body).num_params))
        eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])  # compile
        t0 = time.perf_counter()
        eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
        plain = time.perf_counter() - t0
        steps0 = eng.stats.physics_steps
        tdir = a.out.parent / f"{a.out.stem}_traces" / f"batch_{b}"
        with jax.profiler.trace(str(tdir), create_perfetto_trace=True):
            t0 = time.perf_counter()
            eng.evaluate([body], [params], a.task, duration=a.duration, templates=[ti])
            wall = time.perf_counter() - t0
        steps = (eng.stats.physics_steps - steps0) // b
        names = op_names([t for key, t in eng.hlo_texts().items() if key[1] == b])  # instruction names repeat across programs
        row = {"batch": b, "steps": steps, "wall_s_unprofiled": plain, "step_us_unprofiled": 1e6 * plain / steps,
               "wall_s_profiled": wall, **summarize(tdir, wall, steps, names)}
        result["rows"].append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "top_kernels_us"}), flush=True)
        _write(a.out, result)


if __name__ == "__main__":
    main()
