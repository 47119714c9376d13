"""Which groups a sweep-sized workload runs as under the GPU library, and under a variant whose tight
templates take the geom slots of every sampled body whose tree they hold (not only of the bodies whose
smallest template they are), so that small groups can merge (`templates.merge_groups`). Host-only:
no simulation; on a GPU each extra group costs a latency-bound chain of steps, each extra geom slot a
little per step, and this shows the counts that trade. Since session 34 it groups as the GPU engine
does at each `--merge-below` (a group's bodies may move apart, `Engine.assign`; no `merge_share`);
its committed files predate that.

    python benchmarks/merge_study.py --runs 8 --out benchmarks/results/merge_study_sweep8_cpu.json
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_engine import workload  # noqa: E402
from provenance import provenance  # noqa: E402
from provenance import write_json as _write  # noqa: E402

from mjxevo.sim import hinge_trees as ht  # noqa: E402
from mjxevo.sim.engine import DEFAULT_GPU_CPU_BELOW, GPU_LIBRARY  # noqa: E402
from mjxevo.sim.templates import Template, TemplateLibrary, _sample_boxes, merge_groups, node_boxes, widen_slots  # noqa: E402


def shared_slots(lib: TemplateLibrary, sample_size: int = 3000, seed: int = 0) -> TemplateLibrary:
    """`lib` with every tight template widened to hold the boxes of each sampled body whose hinge
    tree embeds in it (the same deterministic sample `TemplateLibrary.build` uses)."""
    sample = _sample_boxes(sample_size, seed)
    widened = []
    for tpl in lib.templates[: lib.num_tight]:
        slots = list(tpl.geom_slots)
        for tree, boxes in sample:
            if ht.embeds(tree, tpl.tree):
                widen_slots(slots, tree, boxes, tpl.tree)
        widened.append(Template(tpl.tree, tuple(slots)))
    return TemplateLibrary(tuple(widened) + lib.templates[lib.num_tight :], lib.max_hinges, lib.slack, lib.num_tight)


def groups(lib: TemplateLibrary, trees_boxes, episodes: int, merge_below: int) -> dict:
    fits = [lib.fitting(t, b) for t, _, b in trees_boxes]
    # the GPU engine's partial moves (Engine.assign); the threshold is given, with no merge_share
    choice = merge_groups(fits, [episodes] * len(fits), merge_below, lib.size_key, rest_below=DEFAULT_GPU_CPU_BELOW)
    count = collections.Counter(choice)
    return {
        "groups": [{"template": t, "bodies": n, "episodes": n * episodes, "hinges": lib.templates[t].num_hinges,
                    "geoms": lib.templates[t].num_geoms} for t, n in sorted(count.items())],
        "mean_geom_slots_per_body": sum(lib.templates[t].num_geoms * n for t, n in count.items()) / len(choice),
        "mean_boxes_per_body": sum(sum(b) for _, _, b in trees_boxes) / len(trees_boxes),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--bodies", type=int, default=25)
    p.add_argument("--candidates", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="workload seed (bench_engine.py's)")
    p.add_argument("--merge-below", type=int, nargs="+", default=[1024, 8192])
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    bodies, _, _ = workload(a.runs * a.bodies, a.candidates, a.seed)
    trees_boxes = [node_boxes(b) for b in bodies]
    base = TemplateLibrary.build(*GPU_LIBRARY)
    libs = {"gpu_library": base, "shared_tight_slots": shared_slots(base)}
    result = {**provenance(), "runs": a.runs, "bodies": len(bodies), "candidates": a.candidates, "rows": []}
    for name, lib in libs.items():
        for mb in a.merge_below:
            row = {"library": name, "merge_below": mb, **groups(lib, trees_boxes, a.candidates, mb)}
            result["rows"].append(row)
            desc = ", ".join(f"{g['bodies']} in {g['hinges']}h/{g['geoms']}g" for g in row["groups"])
            print(f"{name}, merge_below {mb}: {len(row['groups'])} groups ({desc}); "
                  f"{row['mean_geom_slots_per_body']:.1f} geom slots per body", flush=True)
    if a.out:
        _write(a.out, result)


if __name__ == "__main__":
    main()
