"""Rerun a stored robot (the original's `rerun_best.py`, SPEC §8.3): its body genome and learned brain
from a results file, one episode on C MuJoCo with the run's own task, semantics, physics and episode
length, and the stored figures beside the rerun's for comparison.

The stored brain is the learned genotype (SPEC §6), so the brain's parameters are read back from it.
On a run of the `cpu` engine the rerun repeats the learning's best episode and its fitness equals the
stored final fitness exactly, unless two parameters of the body share a gene (SPEC §3.4): the
write-back kept the last one's value, so the rerun gives both that value and its fitness differs
(`shared_genes` counts them; a few percent of random bodies with hinges have one). Robots an MJX
engine learned on the GPU differ by that engine's fidelity (README, Engines and physics); those it
sent to C MuJoCo workers are exact as on the `cpu` engine. Robots without hinges were never
simulated for fitness (0, SPEC §4.2); their rerun is an episode at rest and `same_fitness` is None.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from mjxevo.body import develop
from mjxevo.body import genotype as body_genotype
from mjxevo.body.tree import Body
from mjxevo.brain import brain_layout, extract_params
from mjxevo.config import ConfigError, Physics, Semantics, from_mapping, semantics
from mjxevo.evolve.population import rank_fitness
from mjxevo.sim.cpu import Episode, run_episode
from mjxevo.store import IndividualRecord, ResultsDB, ResultsDBError, results_path


@dataclasses.dataclass(frozen=True)
class Rerun:
    run: str  # the run's name, e.g. smoke/seed0
    engine: str  # the engine the run learned on
    task: str
    semantics: Semantics
    physics: Physics
    duration: float
    individual: IndividualRecord
    body: Body
    params: np.ndarray  # the brain's parameters, read from the learned genotype
    shared_genes: int  # parameters whose gene another parameter of the body also has
    episode: Episode
    stored_trajectory: np.ndarray | None  # (S, 7), where the robot was a generation's best

    def summary(self) -> dict[str, Any]:
        ind, ep = self.individual, self.episode
        out: dict[str, Any] = dict(
            run=self.run,
            individual=ind.individual_id,
            generation_born=ind.generation_born,
            engine=self.engine,
            task=self.task,
            profile=self.semantics.profile,
            duration=self.duration,
            modules=self.body.num_modules,
            hinges=self.body.num_hinges,
            samples=int(len(ep.times)),
            stored_starting_fitness=ind.starting_fitness,
            stored_final_fitness=ind.final_fitness,
            rerun_fitness=float(ep.fitness),
            # a non-finite episode is stored as -inf (it ranks last, SPEC row 20), the rerun gives NaN
            same_fitness=bool(rank_fitness(ep.fitness) == rank_fitness(ind.final_fitness)) if self.body.num_hinges else None,
            shared_genes=self.shared_genes,
            descriptors=dict(ind.descriptors),  # as stored (SPEC §8.2), as the original's rerun_best.py prints them
        )
        if self.stored_trajectory is not None:
            rerun = np.concatenate([ep.positions, ep.quaternions], axis=1)
            same_shape = rerun.shape == self.stored_trajectory.shape
            out["trajectory_max_abs_diff"] = float(np.max(np.abs(rerun - self.stored_trajectory))) if same_shape else None
        return out


def stored_semantics(config: dict[str, Any], where: str) -> Semantics:
    """The semantics of a run's stored config (ExperimentConfig.to_dict); fields it lacks (added to
    mjxevo after the run) take its profile's values, as the run had."""
    try:
        stored = dict(config["semantics"])
        return semantics(str(stored.pop("profile")), **stored)
    except KeyError as e:
        raise ConfigError(f"{where}: the stored config has no {e.args[0]!r}") from None
    except ConfigError as e:
        raise ConfigError(f"{where}: stored config: {e}") from None


def stored_episode_settings(config: dict[str, Any], where: str) -> tuple[str, Semantics, Physics, float]:
    """The task, semantics (`stored_semantics`), physics and episode length of a run's stored config."""
    sem = stored_semantics(config, where)
    try:
        task = str(config["task"])
        physics = from_mapping(Physics, config["physics"], f"{where}: physics")
    except KeyError as e:
        raise ConfigError(f"{where}: the stored config has no {e.args[0]!r}") from None
    except ConfigError as e:
        raise ConfigError(f"{where}: stored config: {e}") from None
    duration = config.get("duration")
    return task, sem, physics, float(duration) if duration is not None else sem.duration(task)


def rerun(results: str | Path, run: str | None = None, individual: int | None = None) -> Rerun:
    """Rerun `individual` (default: the run's best by final fitness, the first on ties) of run `run`
    (needed when the file holds several) on C MuJoCo."""
    path = results_path(results)
    with ResultsDB(path, readonly=True) as db, db.snapshot():
        runs = db.runs()
        names = [r["name"] for r in runs]
        if not runs:
            raise ResultsDBError(f"{path}: holds no runs")
        if run is None:
            if len(runs) != 1:
                raise ResultsDBError(f"{path}: holds {len(runs)} runs; pick one with --run: {', '.join(names)}")
            (stored,) = runs
        else:
            matches = [r for r in runs if r["name"] == run]
            if not matches:
                raise ResultsDBError(f"{path}: no run {run!r}; runs: {', '.join(names)}")
            if len(matches) > 1:  # a name holds its seed (name/seedN); only a hand-made file repeats one
                raise ResultsDBError(f"{path}: {len(matches)} runs are named {run!r} (seeds {[r['seed'] for r in matches]})")
            (stored,) = matches
        rid = stored["run_id"]
        if individual is None:
            inds = db.individuals(rid)
            if not inds:
                raise ResultsDBError(f"{path}: run {stored['name']!r} has no individuals yet")
            ind = max(inds, key=lambda i: rank_fitness(i.final_fitness))  # as the run ranks them
        else:
            try:
                ind = db.individual(rid, individual)
            except KeyError:
                raise ResultsDBError(f"{path}: run {stored['name']!r} has no individual {individual}") from None
        trajectory = None
        for g in db.generations(rid):
            t = db.trajectory(rid, g["generation"])
            if t is not None and t[0] == ind.individual_id:
                trajectory = t[1]
                break
    where = f"{path}: run {stored['name']!r}"
    task, sem, physics, duration = stored_episode_settings(stored["config"], where)
    body = develop(body_genotype.deserialize(ind.body_genome, f"{where}, individual {ind.individual_id}"), sem.cppn_rule)
    layout = brain_layout(body)
    params = extract_params(layout, ind.brain_genotype)
    _, counts = np.unique(layout.gene_indices, return_counts=True)
    episode = run_episode(body, params, task, sem, physics, duration)
    return Rerun(
        run=stored["name"],
        engine=str(stored["config"].get("engine", "?")),
        task=task,
        semantics=sem,
        physics=physics,
        duration=duration,
        individual=ind,
        body=body,
        params=params,
        shared_genes=int(counts[counts > 1].sum()),
        episode=episode,
        stored_trajectory=trajectory,
    )


def rerun_path(results: str | Path, run: str, individual: int) -> np.ndarray:
    """The (x, y) path, (S, 2), of `rerun(results, run, individual)`: a process pool's job."""
    return rerun(results, run, individual).episode.positions[:, :2]
