"""How often a CPG map outgrows float32 within an episode (SPEC §3.6): random brains of growing gene
spread on drifted random bodies, the state iterated in float32 and in float64 for 150 ticks (a 30-s
rotation episode) and 300 (a 60-s navigation episode). The evidence for `rollout.cpg_advance`,
which gives the batched engines float64's range. CPU only, about a minute.

    python benchmarks/cpg_range.py --out benchmarks/results/cpg_range_cpu.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance, write_json  # noqa: E402

from mjxevo.body.develop import develop  # noqa: E402
from mjxevo.body.genotype import innovation_database, random_drifted_genome  # noqa: E402
from mjxevo.brain.cpg import cpg_network, rk4_map, weight_matrix  # noqa: E402


def first_nonfinite(m: np.ndarray, s: np.ndarray, ticks: int) -> int | None:
    with np.errstate(all="ignore"):
        for k in range(1, ticks + 1):
            s = m @ s
            if not np.all(np.isfinite(s)):
                return k
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bodies", type=int, default=300, help="drifted random genomes (hingeless ones are skipped)")
    p.add_argument("--brains", type=int, default=5, help="random brains per body and spread")
    p.add_argument("--sd", type=float, nargs="+", default=[1.0, 2.0, 3.0, 4.0], help="gene standard deviations")
    p.add_argument("--max-mutations", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    rng = np.random.default_rng(a.seed)
    db = innovation_database()
    nets = [n for n in (cpg_network(develop(random_drifted_genome(rng, db, a.max_mutations))) for _ in range(a.bodies)) if n.num_cpgs]
    rows = []
    for sd in a.sd:
        n32 = {150: 0, 300: 0}
        n64 = {150: 0, 300: 0}
        trials = 0
        for net in nets:
            for _ in range(a.brains):
                m = rk4_map(weight_matrix(net, rng.normal(0.0, sd, net.num_params)))
                s0 = np.full(m.shape[0], math.pi / 4)
                k32 = first_nonfinite(m.astype(np.float32), s0.astype(np.float32), 300)
                k64 = first_nonfinite(m, s0, 300)
                for t in n32:
                    n32[t] += k32 is not None and k32 <= t
                    n64[t] += k64 is not None and k64 <= t
                trials += 1
        rows.append({"gene_sd": sd, "brains": trials,
                     **{f"float32_overflow_by_tick_{t}": n32[t] / trials for t in n32},
                     **{f"float64_overflow_by_tick_{t}": n64[t] / trials for t in n64}})
        print(json.dumps(rows[-1]), flush=True)
    write_json(a.out, {**provenance(), "bodies_with_hinges": len(nets),
                       "mean_hinges": float(np.mean([n.num_cpgs for n in nets])), "initial_state": "pi/4",
                       "max_mutations": a.max_mutations, "seed": a.seed, "rows": rows})


if __name__ == "__main__":
    main()
