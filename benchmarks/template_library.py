"""Template-library trade-off: number of templates (compiled programs) against padding, for several
(max_hinges, slack) settings, weighted by the hinge trees of a realistic robot sample (random initial
genomes with 0-30 mutations, as drift during evolution produces).

    python benchmarks/template_library.py --samples 1500 --out benchmarks/results/template_library.json
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

import numpy as np

from mjxevo.body import develop
from mjxevo.body import genotype as G
from mjxevo.sim import hinge_trees as ht
from mjxevo.sim.templates import TemplateLibrary

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance, write_json  # noqa: E402

SETTINGS = [(12, 0.0), (12, 0.25), (12, 0.34), (12, 0.5), (12, 0.75), (12, 1.0), (11, 0.5), (13, 0.5), (12, 10.0)]


def sample_trees(n: int, seed: int) -> collections.Counter:
    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    out: collections.Counter = collections.Counter()
    for _ in range(n):
        g = G.random_drifted_genome(rng, db, 30)
        out[ht.hinge_tree(develop(g))[0]] += 1
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=1500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    dist = {t: c for t, c in sample_trees(a.samples, a.seed).items() if ht.num_hinges(t) > 0}
    w = sum(dist.values())
    rows = []
    for max_h, slack in SETTINGS:
        t0 = time.perf_counter()
        lib = TemplateLibrary.build(max_h, slack)
        used, hp, h0, gp, g0 = set(), 0, 0, 0, 0
        for t, c in dist.items():
            i = lib.index(t)
            used.add(i)
            hp += c * lib.templates[i].num_hinges
            h0 += c * ht.num_hinges(t)
            gp += c * lib.templates[i].num_geoms
            g0 += c * (1 + 3 * ht.num_hinges(t) + ht.min_bricks(t))
        rows.append({
            "max_hinges": max_h, "slack": slack, "templates": len(lib.templates), "templates_used_by_sample": len(used),
            "hinge_padding": hp / h0, "geom_padding_vs_min_boxes": gp / g0, "build_s": time.perf_counter() - t0,
        })
        print(json.dumps(rows[-1]), flush=True)
    hinges = collections.Counter()
    for t, c in dist.items():
        hinges[ht.num_hinges(t)] += c
    write_json(a.out, {**provenance(), "samples": a.samples, "robots_with_hinges": w,
                                 "distinct_hinge_trees": len(dist), "hinge_count_histogram": dict(sorted(hinges.items())),
                                 "rows": rows})


if __name__ == "__main__":
    main()
