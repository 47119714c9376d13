"""Fidelity study: fitness of random body/brain pairs under a candidate physics against the reference.

    python benchmarks/fidelity.py run --task rotation --physics reference --pairs 200 --out R.json
    python benchmarks/fidelity.py run --task rotation --physics fast_rotation --engine mjx --out F.json
    python benchmarks/fidelity.py run --task rotation --physics reference --pairs 400 --extend R.json --out R400.json
    python benchmarks/fidelity.py compare R.json F.json [more.json ...]
    python benchmarks/fidelity.py compare R400.json F200.json --pairs 200   # the first 200 pairs of each

--extend takes the first pairs' fitness from an earlier run of the same task, seed, physics and engine
and simulates only the pairs after them (pairs are drawn in sequence, so the first n of a larger
sample are the n of a smaller one).

compare prints each candidate's Spearman against the reference with a 95 % paired-bootstrap interval,
and an interval of its difference from the first candidate named (first minus this one).

Pairs are deterministic in --seed: bodies from random initial genomes with 0-20 extra mutations, kept
only if they have a hinge (hinge-less robots are not simulated, SPEC §4.2), and N(0, 1) brains. The
`reference` semantics profile is used throughout; only the physics differs.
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

from mjxevo.body import develop
from mjxevo.body import genotype as G
from mjxevo.brain import brain_layout, extract_params
from mjxevo.brain import genotype as B
from mjxevo.config import PHYSICS_PRESETS, Physics, semantics
from mjxevo.sim.cpu_pool import process_pool

sys.path.insert(0, str(Path(__file__).parent))
from provenance import provenance, write_json  # noqa: E402


def make_pairs(n: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """(serialized genome, CPG parameter vector) pairs."""
    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    out = []
    while len(out) < n:
        g = G.random_drifted_genome(rng, db, 20)
        body = develop(g)
        brain = B.random_genotype(rng)
        if body.num_hinges == 0:
            continue
        out.append((G.serialize(g), extract_params(brain_layout(body), brain)))
    return out


def _cpu_one(job: tuple[str, np.ndarray, str, dict, float | None]) -> float:
    from mjxevo.sim.cpu import run_episode

    text, params, task, physics, duration = job
    body = develop(G.deserialize(text))
    return float(run_episode(body, params, task, semantics("reference"), Physics(**physics), duration=duration).fitness)


def _study(args: argparse.Namespace, physics: Physics) -> dict:
    """The fields that make two runs one study: a run may --extend only a run with the same."""
    return {"task": args.task, "seed": args.seed, "engine": args.engine, "physics": dataclasses.asdict(physics),
            "duration": args.duration or semantics("reference").duration(args.task),
            "library": [args.max_hinges, args.slack] if args.engine == "mjx" else None}


def _extended(path: Path, study: dict, pairs: int) -> dict:
    """The earlier run that --extend names, checked to be the same study as this one."""
    if not path.is_file():
        raise SystemExit(f"--extend {path}: no such file")
    old = json.loads(path.read_text())
    for key, value in study.items():
        if old.get(key) != value:
            raise SystemExit(f"{path}: field {key!r} is {old.get(key)!r}, this run has {value!r}")
    if len(old["fitness"]) >= pairs:
        raise SystemExit(f"{path}: has {len(old['fitness'])} pairs already, --pairs is {pairs}")
    return old


def _part(run: dict, pairs: int, wall_s: float) -> dict:
    return {"pairs": pairs, "wall_s": wall_s, "command": run.get("command"), "host_cpus": run.get("host_cpus")}


def run(args: argparse.Namespace) -> None:
    physics = PHYSICS_PRESETS[args.physics]
    study = _study(args, physics)
    old = _extended(args.extend, study, args.pairs) if args.extend else None
    done = len(old["fitness"]) if old else 0
    pairs = make_pairs(args.pairs, args.seed)[done:]
    t0 = time.perf_counter()
    if args.engine == "cpu":
        jobs = [(t, p, args.task, study["physics"], args.duration) for t, p in pairs]
        with process_pool(args.workers or os.cpu_count()) as pool:  # spawned: a caller (the tests) may hold JAX's threads
            fitness = list(pool.map(_cpu_one, jobs, chunksize=1))
    else:
        from mjxevo.sim.engine import Engine

        from mjxevo.sim.templates import TemplateLibrary

        engine = Engine(physics=physics, semantics=semantics("reference"), merge_below=args.merge_below, buckets=tuple(args.buckets),
                        merge_share=None if args.merge_below is None else 0.0,  # a given threshold is the threshold
                        library=TemplateLibrary.build(args.max_hinges, args.slack), verbose=True,
                        cpu_below=0, cpu_group_episodes=0)  # every pair on the engine under study, none on C MuJoCo
        bodies = [develop(G.deserialize(t)) for t, _ in pairs]
        res = engine.evaluate(bodies, [p[None, :] for _, p in pairs], args.task, duration=args.duration)
        fitness = [float(f[0]) for f in res.fitness]
    wall = time.perf_counter() - t0
    result = {
        **study,
        "physics_preset": args.physics,
        "pairs": args.pairs,
        "fitness": (old["fitness"] if old else []) + fitness,
        "wall_s": (old["wall_s"] if old else 0.0) + wall,  # the whole sample's simulation time
        **provenance(),
        "cpus": os.cpu_count(),
    }
    if old:  # and each part's
        result["parts"] = (old.get("parts") or [_part(old, done, old["wall_s"])]) + [_part(result, args.pairs - done, wall)]
    write_json(args.out, result)
    print(f"{args.task} {args.physics} {args.engine}: {args.pairs} pairs in {result['wall_s']:.1f} s -> {args.out}")


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def spearman_interval(ref: np.ndarray, cand: np.ndarray, base: np.ndarray | None = None,
                      resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % paired-bootstrap interval of Spearman(ref, cand), or, given base, of
    Spearman(ref, base) - Spearman(ref, cand): the pairs are resampled together, so the interval
    says how much of a difference between candidates is the sample's luck."""
    from scipy.stats import bootstrap

    if base is None:
        data, stat = (ref, cand), _spearman
    else:
        data, stat = (ref, base, cand), lambda r, b, c: _spearman(r, b) - _spearman(r, c)
    res = bootstrap(data, stat, paired=True, vectorized=False, n_resamples=resamples,
                    method="percentile", rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def compare(args: argparse.Namespace) -> None:
    ref = json.loads(Path(args.reference).read_text())
    f0 = np.array(ref["fitness"])
    if args.pairs is not None:  # the first pairs of each: pairs are drawn in sequence
        if args.pairs < 1:
            raise SystemExit(f"--pairs {args.pairs}: must be at least 1")
        if args.pairs > len(f0):
            raise SystemExit(f"--pairs {args.pairs}: the reference {args.reference} has {len(f0)} pairs")
        f0 = f0[: args.pairs]
    print(f"reference: {args.reference} ({ref['task']}, {ref['physics_preset']}, {ref['engine']}, n={len(f0)})")
    print(f"{'candidate':40s} {'spearman':>9s} {'95% interval':>15s} {'vs first':>17s} "
          f"{'median|d|':>10s} {'ref |f| med':>11s} {'nonfinite':>9s} {'wall s':>8s}")
    cands = []
    for path in args.candidates:
        c = json.loads(Path(path).read_text())
        if c["task"] != ref["task"] or c["seed"] != ref["seed"]:
            raise SystemExit(f"{path}: task/seed differ from the reference")
        if len(c["fitness"]) < len(f0):
            raise SystemExit(f"{path}: {len(c['fitness'])} pairs, {len(f0)} are compared")
        cands.append((path, c, np.array(c["fitness"])[: len(f0)]))
    first = cands[0][2]
    rows = []
    for i, (path, c, f1) in enumerate(cands):
        ok = np.isfinite(f1) & np.isfinite(f0)
        rho = _spearman(f0[ok], f1[ok])
        lo, hi = spearman_interval(f0[ok], f1[ok], resamples=args.resamples)
        both = ok & np.isfinite(first)
        dlo, dhi = (spearman_interval(f0[both], f1[both], first[both], resamples=args.resamples) if i
                    else (0.0, 0.0))  # the first against itself
        mad = float(np.median(np.abs(f0[ok] - f1[ok])))
        rows.append({"candidate": path, "physics_preset": c["physics_preset"], "engine": c["engine"], "spearman": rho,
                     "spearman_95": [lo, hi], "first_minus_this_95": [dlo, dhi],
                     "median_abs_diff": mad, "nonfinite": int((~ok).sum()), "wall_s": c["wall_s"]})
        print(f"{c['physics_preset'] + ' / ' + c['engine']:40s} {rho:9.3f} {f'[{lo:.3f}, {hi:.3f}]':>15s} "
              f"{f'[{dlo:+.3f}, {dhi:+.3f}]':>17s} {mad:10.4f} {np.median(np.abs(f0)):11.4f} {int((~ok).sum()):9d} {c['wall_s']:8.1f}")
    if args.out:
        write_json(args.out, {**provenance(), "reference": args.reference, "task": ref["task"], "pairs": len(f0),
                              "bootstrap": {"resamples": args.resamples, "method": "percentile, paired", "seed": 0},
                              "rows": rows})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--task", choices=["navigation", "rotation"], required=True)
    r.add_argument("--physics", choices=sorted(PHYSICS_PRESETS), default="reference")
    r.add_argument("--engine", choices=["cpu", "mjx"], default="cpu")
    r.add_argument("--pairs", type=int, default=200)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--duration", type=float, default=None)
    r.add_argument("--workers", type=int, default=None)
    r.add_argument("--max-hinges", type=int, default=12, help="mjx: template library, most hinges of a template")
    r.add_argument("--slack", type=float, default=0.34, help="mjx: template library, hinge slack")
    r.add_argument("--merge-below", type=int, default=None, help="mjx: engine merge_below (default: the engine's)")
    r.add_argument("--buckets", type=int, nargs="+", default=[32, 128, 256, 512, 2048], help="mjx: engine batch buckets")
    r.add_argument("--extend", type=Path, default=None,
                   help="an earlier run of this study with fewer pairs: keep its fitness, simulate only the rest")
    r.add_argument("--out", type=Path, required=True)
    r.set_defaults(func=run)
    c = sub.add_parser("compare")
    c.add_argument("reference")
    c.add_argument("candidates", nargs="+")
    c.add_argument("--pairs", type=int, default=None, help="compare only the first N pairs (default: all of the reference's)")
    c.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples of the 95 %% intervals")
    c.add_argument("--out", type=Path)
    c.set_defaults(func=compare)
    args = p.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
