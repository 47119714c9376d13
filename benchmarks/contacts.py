"""How many robot-floor contacts are active at once (C MuJoCo, margin 0: every counted contact is
active), over the fidelity study's random body/brain pairs: the evidence for MJX's
`max_contact_points` cap, which keeps the K deepest contacts and is exact while at most K are active.

    python benchmarks/contacts.py --task rotation --physics fast_rotation --pairs 100 --out contacts_rotation.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from fidelity import make_pairs  # noqa: E402
from provenance import provenance, write_json  # noqa: E402

from mjxevo.config import PHYSICS_PRESETS, Physics  # noqa: E402
from mjxevo.sim.cpu_pool import process_pool  # noqa: E402


def _one(job) -> list[int]:
    import mujoco

    from mjxevo.body import develop
    from mjxevo.body import genotype as G
    from mjxevo.config import semantics
    from mjxevo.sim import cpu

    text, params, task, physics, duration = job
    hist = np.zeros(257, dtype=np.int64)
    step = mujoco.mj_step

    def counting_step(m, d, n=1):
        for _ in range(n):
            step(m, d)
            hist[min(d.ncon, 256)] += 1

    cpu.mujoco.mj_step = counting_step  # a worker process of its own: patched for its lifetime
    cpu.run_episode(develop(G.deserialize(text)), params, task, semantics("reference"), Physics(**physics), duration=duration)
    return hist.tolist()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=["navigation", "rotation"], required=True)
    p.add_argument("--physics", choices=sorted(PHYSICS_PRESETS), default="fast_rotation")
    p.add_argument("--pairs", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    physics = PHYSICS_PRESETS[a.physics]
    jobs = [(t, q, a.task, dataclasses.asdict(physics), a.duration) for t, q in make_pairs(a.pairs, a.seed)]
    with process_pool(os.cpu_count()) as pool:
        hists = np.array(list(pool.map(_one, jobs, chunksize=1)))
    total = hists.sum(axis=0)
    cdf = np.cumsum(total) / total.sum()
    per_episode_max = [int(np.max(np.nonzero(h)[0])) for h in hists]
    result = {
        **provenance(), "task": a.task, "physics_preset": a.physics, "pairs": a.pairs,
        "steps": int(total.sum()), "histogram": total.tolist(),
        "max_active": int(np.max(np.nonzero(total)[0])),
        "quantiles": {q: int(np.searchsorted(cdf, q)) for q in (0.5, 0.9, 0.99, 0.999, 0.9999)},
        "episode_max_quantiles": {q: float(np.quantile(per_episode_max, q)) for q in (0.5, 0.9, 0.99, 1.0)},
        "fraction_of_steps_over": {k: float(1 - cdf[k]) for k in (8, 12, 16, 20, 24, 32)},
    }
    write_json(a.out, result)
    print(json.dumps({k: v for k, v in result.items() if k != "histogram"}, indent=1))


if __name__ == "__main__":
    main()
