"""The experiment: runs (one or many, sharing the engine's batches) advanced generation by generation,
with a results database written per generation and an orbax checkpoint after every generation.

    sweep = Sweep([(config, seed), ...], out_dir)   # or Sweep.resume(...)
    sweep.run()

Per generation, all runs select and reproduce on the host; then every newborn of every run learns
at once (one engine call per RevDE round per task); then inheritance and survivor selection. A run
killed at any point and resumed from its last checkpoint continues with identical results: all
randomness comes from the run's numpy generator (saved) and JAX keys derived from (seed, generation,
individual id).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import importlib.util
import platform
import re
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import multineat
import numpy as np
import orbax.checkpoint as ocp

from mjxevo.body import descriptors, develop
from mjxevo.body import genotype as body_genotype
from mjxevo.config import ConfigError, ExperimentConfig
from mjxevo.evolve.learning import LearnJob, learn
from mjxevo.evolve.population import Individual, initial_population, rank_fitness, reproduce, select_parents, select_survivors
from mjxevo.store.db import GenerationRecord, IndividualRecord, ResultsDB


class RunExistsError(RuntimeError):
    pass


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("mjxevo", "jax", "jaxlib", "mujoco", "mujoco-mjx", "multineat", "numpy", "orbax-checkpoint", "warp-lang"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def check_engine(config: ExperimentConfig) -> None:
    """Refuse, before anything is written, a config whose engine needs an extra that is not installed
    (an output folder half made with one engine could not be resumed with another)."""
    if config.engine == "mjx-warp" and importlib.util.find_spec("warp") is None:
        raise ConfigError(
            f"{config.name}: engine 'mjx-warp' needs warp-lang (pip install 'mjxevo[warp]'); "
            "or pass --engine mjx (MJX on JAX) or --engine cpu (C MuJoCo)"
        )


@dataclasses.dataclass
class Run:
    config: ExperimentConfig
    seed: int
    rng: np.random.Generator
    innov_db: multineat.InnovationDatabase
    population: list[Individual] = dataclasses.field(default_factory=list)
    generation: int = -1  # last completed generation
    next_id: int = 0
    run_id: int = -1

    @property
    def name(self) -> str:
        return f"{self.config.name}/seed{self.seed}"

    @property
    def done(self) -> bool:
        return self.generation >= self.config.evolution.generations - 1

    def key(self, generation: int, individual: int) -> jax.Array:
        return jax.random.fold_in(jax.random.fold_in(jax.random.key(self.seed), generation), individual)


def engine_key(config: ExperimentConfig) -> tuple:
    """Runs whose configs share this key share one engine (`Sweep.engines`)."""
    return (config.engine, config.physics, config.semantics, config.offload)


def make_engine(config: ExperimentConfig, verbose: bool = False, **options):
    """The config's engine; the config's `offload`, then `options`, go to `Engine` (benchmarks)."""
    if config.engine == "cpu":
        from mjxevo.sim.cpu_engine import CpuEngine

        return CpuEngine(config.physics, config.semantics)
    from mjxevo.sim.engine import Engine

    impl = "warp" if config.engine == "mjx-warp" else "jax"
    return Engine(physics=config.physics, semantics=config.semantics, verbose=verbose, impl=impl,
                  **{**config.offload.engine_options(), **options})


class Sweep:
    """Many runs in one process. `out_dir` holds `results.sqlite` and `checkpoints/<run>/`."""

    def __init__(
        self,
        runs: Sequence[tuple[ExperimentConfig, int]],
        out_dir: str | Path,
        resume: bool = False,
        progress: bool = True,
        verbose: bool = False,
        engines: dict | None = None,
        stop_after: int | None = None,
    ):
        self.out = Path(out_dir)
        self.progress = progress
        self.verbose = verbose
        self.engines = engines if engines is not None else {}
        self.stop_after = stop_after  # for tests: stop after this many generations in this process
        for config in {c.name: c for c, _ in runs}.values():
            check_engine(config)
        names = [f"{c.name}/seed{s}" for c, s in runs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate (config name, seed) in the sweep")
        ckdir = self.out / "checkpoints"
        existing = (self.out / "results.sqlite").exists() or (ckdir.exists() and any(ckdir.iterdir()))
        if existing and not resume:
            raise RunExistsError(f"{self.out}: results already exist; pass --resume to continue, or choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        self.db = ResultsDB(self.out / "results.sqlite")
        self.runs: list[Run] = []
        self._managers: dict[str, ocp.CheckpointManager] = {}
        for config, seed in runs:
            run = Run(config, seed, np.random.default_rng(seed), body_genotype.innovation_database())
            run.run_id = self.db.run_id(run.name, seed, config.to_dict(), versions())
            mgr = ocp.CheckpointManager(
                (ckdir / _safe(run.name)).absolute(), options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True)
            )
            self._managers[run.name] = mgr
            if resume and mgr.latest_step() is not None:
                self._restore(run, int(mgr.latest_step()))
            self.db.delete_generations_after(run.run_id, run.generation)
            self.runs.append(run)

    # --- the loop -------------------------------------------------------------------------------
    def run(self) -> None:
        total = max(r.config.evolution.generations for r in self.runs)
        start = min(r.generation for r in self.runs) + 1
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=start, desc="generation", unit="gen", dynamic_ncols=True)
        done_here = 0
        try:
            while not all(r.done for r in self.runs):
                stats = self.step()
                done_here += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(best=f"{stats['best']:.3f}", mean=f"{stats['mean']:.3f}", eps=f"{stats['episodes_per_s']:.0f}/s")
                if self.stop_after is not None and done_here >= self.stop_after:
                    break
        finally:
            if bar is not None:
                bar.close()
            for mgr in self._managers.values():
                mgr.wait_until_finished()

    def step(self) -> dict[str, float]:
        """Advance every unfinished run by one generation."""
        t0 = time.perf_counter()
        active = [r for r in self.runs if not r.done]
        newborn: dict[str, list[Individual]] = {}
        for run in active:
            g = run.generation + 1
            if g == 0:
                kids = initial_population(run.config, run.seed, run.rng, run.innov_db, run.next_id)
            else:
                pairs = select_parents(run.population, run.config.evolution.offspring_size, run.rng)
                kids = reproduce(run.config, run.population, pairs, run.rng, run.innov_db, g, run.next_id)
            run.next_id += len(kids)
            newborn[run.name] = kids
        # learning: everything that shares an engine, task and episode length is batched together
        groups: dict[tuple, list[tuple[Run, Individual]]] = {}
        for run in active:
            c = run.config
            key = (engine_key(c), c.task, c.episode_duration, c.learning)
            groups.setdefault(key, []).extend((run, ind) for ind in newborn[run.name])
        episodes = 0
        for (ekey, task, duration, learning), members in groups.items():
            if ekey not in self.engines:
                self.engines[ekey] = make_engine(members[0][0].config, self.verbose)
            jobs = [LearnJob(ind, run.key(run.generation + 1, ind.id)) for run, ind in members]
            episodes += learn(jobs, learning, self.engines[ekey], task, duration)
        wall = time.perf_counter() - t0
        bests, means = [], []
        for run in active:
            g = run.generation + 1
            kids = newborn[run.name]
            for ind in kids:
                lamarckian = run.config.inheritance == "lamarckian"
                gen0_learned = g == 0 and run.config.semantics.darwinian_learned_generation0
                if lamarckian or gen0_learned:
                    ind.brain = ind.saved_brain.copy()
            run.population = kids if g == 0 else select_survivors(run.config, run.population, kids)
            run.generation = g
            finals = np.array([rank_fitness(i.final_fitness) for i in run.population])
            bests.append(float(finals.max()))
            means.append(float(np.mean(finals[np.isfinite(finals)])) if np.isfinite(finals).any() else -np.inf)
            self._write(run, kids, wall, bests[-1], means[-1])
            self._checkpoint(run)
        return {"best": max(bests), "mean": float(np.mean(means)), "episodes_per_s": episodes / max(wall, 1e-9)}

    # --- results --------------------------------------------------------------------------------
    def _write(self, run: Run, kids: list[Individual], wall: float, best: float, mean: float) -> None:
        records = []
        for ind in kids:
            d = dataclasses.asdict(descriptors(ind.body))
            records.append(
                IndividualRecord(
                    individual_id=ind.id,
                    generation_born=ind.generation,
                    parents=ind.parents,
                    body_genome=body_genotype.serialize(ind.genome),
                    brain_genotype=ind.saved_brain,
                    starting_fitness=ind.starting_fitness,
                    final_fitness=ind.final_fitness,
                    num_hinges=ind.body.num_hinges,
                    descriptors={k: d[k] for k in ("absolute_size", "proportion", "num_bricks", "rel_num_limbs", "symmetry", "branching", "coverage")},
                    learning_curve=ind.learning_curve if ind.learning_curve is not None else np.zeros(0),
                )
            )
        top = max(run.population, key=lambda i: rank_fitness(i.final_fitness))
        learners = [i for i in kids if i.body.num_hinges > 0]
        self.db.write_generation(
            run.run_id,
            GenerationRecord(
                generation=run.generation,
                new_individuals=tuple(records),
                population=tuple(i.id for i in run.population),
                best_final_fitness=best,
                mean_final_fitness=mean,
                wall_s=wall,
                episodes=len(learners) * run.config.learning.assessments,
                nonfinite=sum(i.nonfinite for i in kids),
                best_trajectory=(top.id, top.best_samples) if top.best_samples is not None else None,
            ),
        )

    # --- checkpoints ----------------------------------------------------------------------------
    def _checkpoint(self, run: Run) -> None:
        pop = run.population
        g = run.config.learning.generations
        arrays = {
            "brains": np.stack([i.brain for i in pop]),
            "saved_brains": np.stack([i.saved_brain for i in pop]),
            "fitness": np.array([[i.starting_fitness, i.final_fitness] for i in pop], dtype=np.float64),
            "curves": np.stack([_pad(i.learning_curve, g) for i in pop]),
        }
        samples = [i.best_samples for i in pop if i.best_samples is not None]
        if samples:
            s = samples[0].shape[0]
            arrays["samples"] = np.stack([i.best_samples if i.best_samples is not None else np.full((s, 7), np.nan) for i in pop])
        meta = {
            "generation": run.generation,
            "next_id": run.next_id,
            "rng": run.rng.bit_generator.state,
            "innovation_db": run.innov_db.Serialize(),
            "ids": [i.id for i in pop],
            "born": [i.generation for i in pop],
            "parents": [list(i.parents) for i in pop],
            "genomes": [body_genotype.serialize(i.genome) for i in pop],
            "nonfinite": [i.nonfinite for i in pop],
            "has_samples": [i.best_samples is not None for i in pop],
            "learned_curve": [i.learning_curve is not None and len(i.learning_curve) > 0 for i in pop],
        }
        mgr = self._managers[run.name]
        mgr.save(run.generation, args=ocp.args.Composite(arrays=ocp.args.StandardSave(arrays), meta=ocp.args.JsonSave(meta)))
        mgr.wait_until_finished()

    def _restore(self, run: Run, step: int) -> None:
        r = self._managers[run.name].restore(step, args=ocp.args.Composite(arrays=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))
        a, m = r["arrays"], r["meta"]
        run.generation, run.next_id = int(m["generation"]), int(m["next_id"])
        run.rng.bit_generator.state = m["rng"]
        run.innov_db = multineat.InnovationDatabase()
        run.innov_db.Deserialize(m["innovation_db"])
        pop = []
        for k, ident in enumerate(m["ids"]):
            genome = body_genotype.deserialize(m["genomes"][k], f"checkpoint of {run.name}")
            curve = np.asarray(a["curves"][k]) if m["learned_curve"][k] else np.zeros(0)
            pop.append(
                Individual(
                    id=int(ident),
                    generation=int(m["born"][k]),
                    parents=tuple(int(p) for p in m["parents"][k]),
                    genome=genome,
                    body=develop(genome, run.config.semantics.cppn_rule),
                    brain=np.asarray(a["brains"][k]),
                    saved_brain=np.asarray(a["saved_brains"][k]),
                    starting_fitness=float(a["fitness"][k, 0]),
                    final_fitness=float(a["fitness"][k, 1]),
                    learning_curve=curve,
                    best_samples=np.asarray(a["samples"][k]) if m["has_samples"][k] else None,
                    nonfinite=int(m["nonfinite"][k]),
                )
            )
        run.population = pop

    def close(self) -> None:
        for e in self.engines.values():
            if hasattr(e, "close"):
                e.close()
        for mgr in self._managers.values():
            mgr.close()
        self.db.close()


def _pad(curve: np.ndarray | None, n: int) -> np.ndarray:
    out = np.full(n, np.nan)
    if curve is not None and len(curve):
        out[: len(curve)] = curve
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def parse_seeds(spec: str) -> list[int]:
    """'0-9' -> 0..9; '1,3,5' and mixtures like '0-2,7' work too."""
    out: list[int] = []
    for part in spec.split(","):
        part = part.strip()
        if re.fullmatch(r"\d+", part):
            out.append(int(part))
        elif m := re.fullmatch(r"(\d+)-(\d+)", part):
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise ValueError(f"seed range {part!r} is empty")
            out.extend(range(lo, hi + 1))
        else:
            raise ValueError(f"bad seed list {spec!r}: expected e.g. 0-9 or 1,3,5")
    return out


__all__ = ["Run", "RunExistsError", "Sweep", "parse_seeds", "versions"]
