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

import collections
import contextlib
import dataclasses
import errno
import hashlib
import importlib.metadata
import importlib.util
import os
import platform
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import multineat
import numpy as np
import orbax.checkpoint as ocp

from mjxevo.body import descriptors, develop
from mjxevo.body import genotype as body_genotype
from mjxevo.config import MAX_SEED, ConfigError, ExperimentConfig, check_seed
from mjxevo.evolve.learning import LearnJob, learn, resting_samples
from mjxevo.evolve.population import Individual, initial_population, rank_fitness, reproduce, select_parents, select_survivors
from mjxevo.store.db import GenerationRecord, IndividualRecord, ResultsDB, canonical_json
from mjxevo.store.files import fsync_dir, fsync_tree


class RunExistsError(RuntimeError):
    pass


FAULT_EXIT = 86
MAX_SEEDS = 100_000  # in one sweep


def _fault(point: str, generation: int, run: int) -> None:
    """For the kill tests: MJXEVO_FAULT="point:generation[:run]" ends the process at that point as a
    kill would (no cleanup). Points: `learned` (a generation learned, nothing written), `written` (run
    index `run` of the sweep written to the database, not checkpointed), `checkpointed` (and saved)."""
    spec = os.environ.get("MJXEVO_FAULT")
    if spec and spec in (f"{point}:{generation}", f"{point}:{generation}:{run}"):
        print(f"mjxevo: MJXEVO_FAULT={spec}: ending the process here, as a kill would", file=sys.stderr, flush=True)
        os._exit(FAULT_EXIT)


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


def learning_group(config: ExperimentConfig) -> tuple:
    """The newborns of runs whose configs share this key learn together: one engine call per RevDE
    round (`Sweep.step`)."""
    return (engine_key(config), config.task, config.episode_duration, config.learning)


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
        for _, seed in runs:
            check_seed(seed)
        names = [f"{c.name}/seed{s}" for c, s in runs]
        twice = sorted(n for n, k in collections.Counter(names).items() if k > 1)
        if twice:
            raise ValueError(f"the sweep names run(s) {', '.join(twice)} more than once (a config name with a seed, "
                             "from two config files with the same `name` or a repeated seed)")
        folders = collections.Counter(_safe(n).lower() for n in set(names))
        if any(k > 1 for k in folders.values()):  # e.g. "T" and "t": one folder on a case-insensitive file system
            clash = sorted(n for n in set(names) if folders[_safe(n).lower()] > 1)
            raise ValueError(f"runs {', '.join(clash)} differ only in letter case; rename a config (its `name`)")
        ckdir = self.out / "checkpoints"
        db_path = self.out / "results.sqlite"
        existing = db_path.exists() or (ckdir.exists() and any(ckdir.iterdir()))
        if existing and not resume:
            raise RunExistsError(f"{self.out}: results already exist; pass --resume to continue, or choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        self.db = ResultsDB(db_path)
        self.runs: list[Run] = []
        self._managers: dict[str, ocp.CheckpointManager] = {}
        try:
            if resume:
                self._check_resumed_runs(names)
            for config, seed in runs:
                run = Run(config, seed, np.random.default_rng(seed), body_genotype.innovation_database())
                run.run_id = self.db.run_id(run.name, seed, config.to_dict(), versions())
                self._managers[run.name] = ocp.CheckpointManager(
                    (ckdir / _safe(run.name)).absolute(), options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True)
                )
                self.runs.append(run)
            if resume:
                self._resume()
        except BaseException:  # a refused resume leaves the files closed (the engines are the caller's)
            with contextlib.suppress(Exception):
                self._close_files()
            raise

    def _check_resumed_runs(self, names: list[str]) -> None:
        """A resume must name the runs the output was started with, all of them: a new seed or config
        name would start a second run beside them in the same folder, and a part of a sweep would
        learn in other batches and leave the rest generations behind."""
        rows = self.db.runs()
        stored = {r["name"]: r["run_id"] for r in rows}
        started = any(self.db.last_generation(i) is not None for i in stored.values())
        new, left = sorted(set(names) - set(stored)), sorted(set(stored) - set(names))
        if left or (started and new):  # (new runs in an unstarted output: a kill during __init__ registered a part)
            raise RunExistsError(
                f"{self.db.path}: --resume: this output holds run(s) {', '.join(sorted(stored))}"
                + (f", not {', '.join(new)}" if new else "") + (f"; {', '.join(left)} would be left behind" if left else "")
                + "; resume with all the configs and seeds it was started with (a part of a sweep would learn in "
                "other batches, and fall out of step with the rest), or choose another --out"
            )
        now = versions()
        changed = sorted({k for r in rows for k, v in r["versions"].items() if now.get(k, v) != v})
        if changed:  # identical results need the same stack; say so, but let the user go on
            was = {k: sorted({r["versions"][k] for r in rows if k in r["versions"]}) for k in changed}
            print(f"{self.db.path}: warning: resuming with other package versions than the runs were started with: "
                  + "; ".join(f"{k} {'/'.join(was[k])} -> {now[k]}" for k in changed), file=sys.stderr)

    def _resume(self) -> None:
        """Restore every run from its checkpoint, all at the same sweep step, and drop what a kill left
        after it. Generation g is written to the database before its checkpoint, so a run's database
        may be one generation ahead of its checkpoint; and runs are checkpointed one after another, so
        a sweep killed mid-step may have some runs one generation ahead of the others. Those are
        rolled back to their previous checkpoint (two are kept), so that every generation is learned
        in the same batches as in an uninterrupted sweep. A newest checkpoint that cannot be read (a
        power loss, `_newest_readable`) counts as not written, and is moved aside, not deleted."""
        last, read, damaged = {}, {}, {}
        for run in self.runs:
            step, read[run.name], damaged[run.name] = self._newest_readable(run)
            last[run.name] = -1 if step is None else step
            stored = self.db.last_generation(run.run_id)
            stored = -1 if stored is None else stored
            if not last[run.name] <= stored <= last[run.name] + 1:
                where = self._managers[run.name].directory
                bad = "; ".join(f"checkpoint {k} cannot be read ({why})" for k, why in damaged[run.name])
                if step is not None:
                    ck = f"its {'newest readable ' if bad else ''}checkpoint ({where}) is at generation {last[run.name]}"
                else:
                    ck = f"it has no {'readable ' if bad else ''}checkpoint in {where}"
                held = f"generations up to {stored}" if stored >= 0 else "no generation"
                raise RunExistsError(
                    f"{self.db.path}: --resume: the database holds {held} of run {run.name}, but {ck}"
                    + (f" ({bad})" if bad else "") + "; a killed run leaves at most one generation more in the "
                    "database than in its checkpoint, so part of this output was changed by hand or lost: "
                    "nothing was resumed or deleted"
                )
        unfinished = [last[r.name] for r in self.runs if last[r.name] < r.config.evolution.generations - 1]
        floor = min(unfinished) if unfinished else None
        ahead = [n for n, v in last.items() if floor is not None and v > floor + 1]
        if ahead:
            raise RunExistsError(f"{self.out}: --resume: run(s) {', '.join(ahead)} are more than one generation ahead of "
                                 f"the sweep's others (at {floor}), which a kill cannot leave: nothing was resumed or deleted")
        targets = {r.name: last[r.name] if floor is None else min(last[r.name], floor) for r in self.runs}
        for run in self.runs:  # every restore (and its checks) before anything is deleted
            mgr, target = self._managers[run.name], targets[run.name]
            if target < 0:
                continue
            if target not in mgr.all_steps():
                raise RunExistsError(f"{mgr.directory}: --resume: the sweep's other runs need generation {target} of "
                                     f"{run.name}, whose checkpoint is gone (steps {sorted(mgr.all_steps())})")
            if target == last[run.name]:
                self._apply(run, *read[run.name])
                continue
            got, why = self._try_read(run, target)
            if got is None:
                raise RunExistsError(f"{mgr.directory}: --resume: the sweep's other runs need generation {target} of "
                                     f"{run.name}, whose checkpoint cannot be read ({why}): nothing was resumed or deleted")
            self._apply(run, *got)
        for run in self.runs:
            mgr, target = self._managers[run.name], targets[run.name]
            aside = []
            for step, why in damaged[run.name]:  # kept for a look, out of the manager's folder
                dest = _free_path(Path(mgr.directory).parent / f"{Path(mgr.directory).name}.damaged" / str(step))
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(Path(mgr.directory) / str(step), dest)
                aside.append(f"checkpoint {step} of run {run.name} cannot be read ({why}); moved to {dest}")
            if aside:
                mgr.reload()
                start = f"checkpoint {target}" if target >= 0 else "the start"
                print(f"{mgr.directory}: --resume: " + "; ".join(aside) + f"; resuming from {start}", file=sys.stderr)
            for step in mgr.all_steps():  # checkpoints first: a kill in between leaves a valid state
                if step > target:
                    mgr.delete(step)
            fsync_dir(mgr.directory)  # and a power loss: the deletions on disk before the database's
            self.db.delete_generations_after(run.run_id, target)
        starts = sorted({r.generation + 1 for r in self.runs if not r.done})
        if all(v < 0 for v in last.values()):
            print(f"{self.out}: --resume found no {'readable ' if any(damaged.values()) else ''}checkpoint; "
                  "starting at generation 0", file=sys.stderr)
        elif starts:
            print(f"{self.out}: resuming {len(self.runs)} run(s) at generation {', '.join(map(str, starts))}", file=sys.stderr)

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
            groups.setdefault(learning_group(run.config), []).extend((run, ind) for ind in newborn[run.name])
        episodes = 0
        for (ekey, task, duration, learning), members in groups.items():
            if ekey not in self.engines:
                self.engines[ekey] = make_engine(members[0][0].config, self.verbose)
            jobs = [LearnJob(ind, run.key(run.generation + 1, ind.id)) for run, ind in members]
            episodes += learn(jobs, learning, self.engines[ekey], task, duration)
        wall = time.perf_counter() - t0
        _fault("learned", active[0].generation + 1, 0)
        bests, means = [], []
        for index, run in enumerate(active):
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
            _fault("written", g, index)
            self._checkpoint(run)
            _fault("checkpointed", g, index)
        return {"best": max(bests), "mean": float(np.mean(means)), "episodes_per_s": episodes / max(wall, 1e-9)}

    # --- results --------------------------------------------------------------------------------
    def _write(self, run: Run, kids: list[Individual], wall: float, best: float, mean: float) -> None:
        records = []
        for ind in kids:
            d = dataclasses.asdict(descriptors(ind.body, run.config.semantics.descriptor_grid))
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
        if top.best_samples is None and top.body.num_hinges == 0:  # kept, and checkpointed, with the robot
            c = run.config
            top.best_samples = resting_samples(top.body, c.task, c.semantics, c.physics, c.episode_duration)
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
            "run": run.name,
            "config_sha256": config_digest(run.config),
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
        fsync_tree(Path(mgr.directory) / str(run.generation))  # before the next generation's database write

    def _newest_readable(self, run: Run) -> tuple[int | None, tuple | None, list[tuple[int, str]]]:
        """The run's newest checkpoint that can be read, what it holds, and the newer ones that cannot
        (step, why). A power loss can damage the newest (orbax renames it into place before its files
        reach the disk; `_checkpoint` flushes them right after, before the next generation's database
        write), so the one before it is then the run's state; `_resume` checks the database against it
        as after a kill. Errors that say nothing about the files (memory, permissions, too many open
        files) are raised."""
        damaged: list[tuple[int, str]] = []
        for step in sorted(self._managers[run.name].all_steps(), reverse=True):
            got, why = self._try_read(run, int(step))
            if got is not None:
                return int(step), got, damaged
            damaged.append((int(step), why))
        return None, None, damaged

    def _try_read(self, run: Run, step: int) -> tuple[tuple | None, str | None]:
        """(`_read(run, step)`, None), or (None, why) where the checkpoint's files cannot be read;
        errors that say nothing about them (memory, permissions, too many open files) are raised."""
        try:
            return self._read(run, step), None
        except RunExistsError:
            raise
        except Exception as e:  # what orbax, tensorstore or json raise on a damaged file
            if isinstance(e, MemoryError) or (isinstance(e, OSError) and e.errno in _NOT_DAMAGE):
                raise
            return None, f"{type(e).__name__}: {str(e)[:300]}"

    def _read(self, run: Run, step: int) -> tuple[dict, dict, list]:
        r = self._managers[run.name].restore(step, args=ocp.args.Composite(arrays=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))
        a, m = r["arrays"], r["meta"]
        for field, mine in (("run", run.name), ("config_sha256", config_digest(run.config))):
            if m.get(field, mine) != mine:  # absent in checkpoints of older versions
                raise RunExistsError(f"{self._managers[run.name].directory}: checkpoint {step} belongs to another "
                                     f"{'run' if field == 'run' else 'config'} ({field} {m[field]!r}, expected {mine!r})")
        genomes = [body_genotype.deserialize(g, f"checkpoint {step} of {run.name}") for g in m["genomes"]]
        return a, m, genomes

    def _apply(self, run: Run, a: dict, m: dict, genomes: list) -> None:
        run.generation, run.next_id = int(m["generation"]), int(m["next_id"])
        run.rng.bit_generator.state = m["rng"]
        run.innov_db = multineat.InnovationDatabase()
        run.innov_db.Deserialize(m["innovation_db"])
        pop = []
        for k, ident in enumerate(m["ids"]):
            genome = genomes[k]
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
        self._close_files()

    def _close_files(self) -> None:
        for mgr in self._managers.values():
            mgr.close()
        self.db.close()


def config_digest(config: ExperimentConfig) -> str:
    """SHA-256 of the config as the database stores it (canonical JSON)."""
    return hashlib.sha256(canonical_json(config.to_dict()).encode()).hexdigest()


# OSError codes of a checkpoint read that say nothing about the checkpoint's files
_NOT_DAMAGE = frozenset({errno.EACCES, errno.EPERM, errno.EMFILE, errno.ENFILE, errno.ENOMEM, errno.EINTR, errno.EAGAIN})


def _free_path(path: Path) -> Path:
    """`path`, or `path.1`, `path.2`, ...: the first that does not exist."""
    k, out = 0, path
    while out.exists():
        k += 1
        out = path.with_name(f"{path.name}.{k}")
    return out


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
        if re.fullmatch(r"[0-9]+", part):
            out.append(int(part))
        elif m := re.fullmatch(r"([0-9]+)-([0-9]+)", part):
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise ValueError(f"--seeds: range {part!r} is empty")
            if len(out) + hi - lo >= MAX_SEEDS:
                raise ValueError(f"--seeds: {spec!r} has more than {MAX_SEEDS} seeds")
            out.extend(range(lo, hi + 1))
        else:
            raise ValueError(f"--seeds: bad seed list {spec!r}: expected e.g. 0-9 or 1,3,5")
    if len(out) > MAX_SEEDS:
        raise ValueError(f"--seeds: {spec!r} has more than {MAX_SEEDS} seeds")
    for seed in out:
        if seed > MAX_SEED:
            raise ValueError(f"--seeds: seed {seed} is above {MAX_SEED}")
    twice = sorted(s for s, n in collections.Counter(out).items() if n > 1)
    if twice:
        raise ValueError(f"--seeds: seed(s) {', '.join(map(str, twice))} listed more than once in {spec!r}")
    return out


__all__ = ["Run", "RunExistsError", "Sweep", "config_digest", "engine_key", "learning_group", "make_engine", "parse_seeds", "versions"]
