"""Learning of newborn robots (SPEC §5): RevDE over their CPG parameters, all robots of a batch at
once, every RevDE round one engine call for all of their candidates."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import jax
import numpy as np

from mjxevo.body import Body
from mjxevo.brain import brain_layout, extract_params, write_back
from mjxevo.config import LearningConfig, Physics, Semantics
from mjxevo.evolve.population import Individual
from mjxevo.learn.revde import RevDE, optimize_many


MIN_ROBOTS = 32  # smallest padded robot count of a RevDE batch: a run's 25 newborns, most of its 50 first
MIN_WIDTH = 32  # smallest padded parameter width: 1,500 drifted 10-module bodies had at most 24 parameters


def shape_bucket(n: int, minimum: int) -> int:
    """n rounded up to a power of two, at least `minimum`."""
    return max(minimum, 1 << max(n - 1, 0).bit_length())


class Evaluator(Protocol):
    def evaluate(self, bodies, params, task, duration=None): ...


@dataclasses.dataclass(frozen=True)
class LearnJob:
    individual: Individual
    key: jax.Array  # typed PRNG key of this individual's RevDE


def resting_samples(body: Body, task: str, semantics: Semantics, physics: Physics, duration: float) -> np.ndarray:
    """The (S, 7) samples of a robot without hinges, which never learns (SPEC §4.2) but can be a
    generation's best: one episode on C MuJoCo, in which it only settles."""
    from mjxevo.sim.cpu import simulate

    traj = simulate(body, np.zeros(0), task, semantics, physics, duration)
    return np.concatenate([traj.positions, traj.quaternions], axis=1)


def learn(jobs: Sequence[LearnJob], learning: LearningConfig, engine: Evaluator, task: str, duration: float) -> int:
    """Learn every job's robot in place; returns the number of episodes simulated.

    Robots without hinges are not simulated: starting = final = 0 (SPEC §4.2). The learned genotype
    (`saved_brain`) is the inherited one with the best parameters written back (SPEC §6).
    """
    learners = []
    for job in jobs:
        ind = job.individual
        if ind.body.num_hinges == 0:
            ind.starting_fitness = ind.final_fitness = 0.0
            ind.saved_brain = ind.brain.copy()
            ind.learning_curve = np.zeros(0)
            ind.best_samples = None
        else:
            learners.append(job)
    if not learners:
        return 0
    layouts = [brain_layout(j.individual.body) for j in learners]
    sizes = [lay.num_params for lay in layouts]
    # RevDE's jitted steps are compiled per (robots, width): padded to powers of two, a run compiles a
    # few shapes once instead of new ones every generation. A robot's result does not depend on the
    # padding (its own row and columns only; tested).
    B, D = len(learners), shape_bucket(max(sizes), MIN_WIDTH)
    B_pad = shape_bucket(B, MIN_ROBOTS)
    inherited = np.zeros((B_pad, D))
    mask = np.zeros((B_pad, D), dtype=bool)
    for b, (job, lay) in enumerate(zip(learners, layouts)):
        inherited[b, : sizes[b]] = extract_params(lay, job.individual.brain)
        mask[b, : sizes[b]] = True
    inherited[B:], mask[B:] = inherited[0], mask[0]  # padding rows learn a copy of robot 0, unsimulated
    strategy = RevDE(
        num_params=D,
        popsize=learning.population_size,
        num_generations=learning.generations,
        F=learning.scaling,
        cross_prob=learning.cross_prob,
        init_sigma=learning.init_sigma,
    )
    bodies = [j.individual.body for j in learners]
    best_fitness = np.full(len(learners), -np.inf)
    best_samples: list[np.ndarray | None] = [None] * len(learners)
    episodes = 0

    def evaluate(candidates: jax.Array) -> np.ndarray:
        nonlocal episodes
        cands = np.asarray(candidates, dtype=np.float64)
        res = engine.evaluate(bodies, [cands[b, :, : sizes[b]] for b in range(len(bodies))], task, duration=duration)
        out = np.stack([np.where(np.isfinite(f), f, -np.inf) for f in res.fitness])
        for b in range(len(bodies)):
            learners[b].individual.nonfinite += int(np.sum(~np.isfinite(out[b])))
            k = int(np.argmax(out[b]))
            if out[b, k] > best_fitness[b] or best_samples[b] is None:
                best_fitness[b], best_samples[b] = out[b, k], res.samples[b][k]
        episodes += out.size
        return np.concatenate([out, np.repeat(out[:1], B_pad - B, axis=0)])

    keys = jax.numpy.stack([j.key for j in learners] + [learners[0].key] * (B_pad - B))
    result, _ = optimize_many(keys, inherited, mask, evaluate, strategy)
    best = np.asarray(result.best_params, dtype=np.float64)  # whole arrays: one transfer each
    starting, final = np.asarray(result.starting_fitness), np.asarray(result.final_fitness)
    curves = np.asarray(result.learning_curve, dtype=np.float64)
    for b, (job, lay) in enumerate(zip(learners, layouts)):
        ind = job.individual
        ind.starting_fitness = float(starting[b])
        ind.final_fitness = float(final[b])
        ind.learning_curve = curves[b]
        ind.saved_brain = write_back(lay, ind.brain, best[b, : sizes[b]])
        ind.best_samples = best_samples[b]
    return episodes
