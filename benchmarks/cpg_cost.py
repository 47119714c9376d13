"""The cost of the rollout's CPG map in float64's range (rollout.cpg_advance) against a plain float32
`matrix @ state`, per tick, and how far each is from the float64 map: on a GPU the plain dot may run at
TF32 (XLA's default precision there), which the engines used before the split map.

    python benchmarks/cpg_cost.py --batches 768 8192 --out cpg_cost.json

Each variant is a jitted scan of --ticks ticks over a vmapped batch of random CPG brains (gene sd 1,
the RevDE start) on drifted random bodies padded to --hinges hinges (--unique of them, tiled), the
ticks' outputs summed so nothing is left unused. Times are the best of --repeats calls after a
warm-up call, in one process: compare them with each other, and per tick with a physics tick
(50-200 steps of 0.3-0.9 ms on a GPU).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance, write_json  # noqa: E402


def brains(rng: np.random.Generator, batch: int, hinges: int, sd: float, max_mutations: int = 10) -> tuple[np.ndarray, ...]:
    """RK4 CPG maps of random brains on drifted random bodies of 1..`hinges` hinges, padded to a
    2·hinges state as in a template (live: the entries that exist), and their initial states (pi/4)."""
    from mjxevo.body.develop import develop
    from mjxevo.body.genotype import innovation_database, random_drifted_genome
    from mjxevo.brain.cpg import cpg_network, rk4_map, weight_matrix

    db = innovation_database()
    n = 2 * hinges
    mats, states, lives = np.zeros((batch, n, n)), np.zeros((batch, n)), np.zeros((batch, n), bool)
    k = 0
    while k < batch:
        net = cpg_network(develop(random_drifted_genome(rng, db, max_mutations)))
        if not 0 < net.num_cpgs <= hinges:
            continue
        m = rk4_map(weight_matrix(net, rng.normal(0.0, sd, net.num_params)))
        c = m.shape[0]
        mats[k, :c, :c], states[k, :c], lives[k, :c] = m, math.pi / 4, True
        k += 1
    return mats, states, lives


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, nargs="+", default=[768, 8192])
    p.add_argument("--hinges", type=int, default=20, help="the template's hinges (state 2H); the paper run's largest is 20")
    p.add_argument("--ticks", type=int, default=300, help="ticks a scan runs (a 60-s navigation episode: 300; a 30-s rotation one: 150)")
    p.add_argument("--sd", type=float, default=1.0, help="gene standard deviation of the random brains")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--unique", type=int, default=256, help="distinct brains, tiled to each batch")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import jax
    import jax.numpy as jnp

    from mjxevo.sim.rollout import cpg_advance, cpg_split, cpg_value

    pool = brains(np.random.default_rng(a.seed), a.unique, a.hinges, a.sd)
    # the float64 map on the host at the scan's last tick, once for the pool: what every variant is measured against
    pool_ref = pool[1]
    for _ in range(a.ticks):
        pool_ref = np.einsum("bij,bj->bi", pool[0], pool_ref)
    rows = []
    for batch in a.batches:
        mats, states, lives, ref = (np.resize(x, (batch, *x.shape[1:])) for x in (*pool, pool_ref))
        m32, s32, lv = jnp.asarray(mats, jnp.float32), jnp.asarray(states, jnp.float32), jnp.asarray(lives)

        def split(m, s, live):
            def tick(c, _):
                mant, expo = cpg_advance(m, *c, live)
                return (mant, expo), jnp.sum(jnp.tanh(cpg_value(mant, expo)))
            c, out = jax.lax.scan(tick, cpg_split(s), None, length=a.ticks)
            return cpg_value(*c), jnp.sum(out)

        def plain(precision):
            def run(m, s, live):
                def tick(c, _):
                    c = jnp.dot(m, c, precision=precision)
                    return c, jnp.sum(jnp.tanh(c))
                c, out = jax.lax.scan(tick, s, None, length=a.ticks)
                return c, jnp.sum(out)
            return run

        variants = {"split": split, "plain_default": plain(None), "plain_highest": plain(jax.lax.Precision.HIGHEST)}
        for name, fn in variants.items():
            f = jax.jit(jax.vmap(fn))
            t0 = time.perf_counter()
            last, _ = jax.block_until_ready(f(m32, s32, lv))
            compile_s = time.perf_counter() - t0
            best = np.inf
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(f(m32, s32, lv))
                best = min(best, time.perf_counter() - t0)
            last = np.asarray(last, np.float64)
            ok = np.isfinite(ref) & (np.abs(ref) > 0)
            rel = np.abs(last - ref)[ok] / np.abs(ref)[ok]
            row = {"batch": batch, "variant": name, "compile_s": round(compile_s, 3), "scan_s": best,
                   "per_tick_us": best / a.ticks * 1e6,
                   "rel_err_median": float(np.median(rel)) if rel.size else None,
                   "rel_err_p99": float(np.quantile(rel, 0.99)) if rel.size else None,
                   "nonfinite": int(np.sum(~np.isfinite(last))), "ref_nonfinite": int(np.sum(~np.isfinite(ref)))}
            rows.append(row)
            print(f"batch {batch:6d} {name:14s} {row['per_tick_us']:9.2f} us/tick  rel err median {row['rel_err_median']:.2e} "
                  f"p99 {row['rel_err_p99']:.2e}  nonfinite {row['nonfinite']} (float64 {row['ref_nonfinite']})", flush=True)
    write_json(a.out, {**provenance(), "devices": [str(d) for d in jax.devices()], "hinges": a.hinges, "ticks": a.ticks,
                       "sd": a.sd, "unique": a.unique, "repeats": a.repeats, "rows": rows})


if __name__ == "__main__":
    main()
