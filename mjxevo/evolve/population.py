"""Individuals and the per-run evolutionary operators (SPEC §4, §6): initial population, parent
tournaments, reproduction of bodies and brains, survivor selection."""

from __future__ import annotations

import dataclasses
import random

import multineat
import numpy as np

from mjxevo.body import develop
from mjxevo.body import genotype as body_genotype
from mjxevo.body.tree import Body
from mjxevo.brain import genotype as brain_genotype
from mjxevo.config import ExperimentConfig

MAX_TOURNAMENT_TRIES = 10_000


@dataclasses.dataclass
class Individual:
    """One robot. `brain` is what the population carries and passes on (learned under Lamarckian
    inheritance); `saved_brain` is what the results store (always the learned genotype, SPEC §6)."""

    id: int
    generation: int
    parents: tuple[int, ...]
    genome: multineat.Genome
    body: Body
    brain: np.ndarray
    saved_brain: np.ndarray | None = None
    starting_fitness: float = float("nan")
    final_fitness: float = float("nan")
    learning_curve: np.ndarray | None = None
    best_samples: np.ndarray | None = None  # (S, 7) 5 Hz samples of the best learning episode
    nonfinite: int = 0  # non-finite learning episodes (SPEC row 20: counted and reported)

    @property
    def learned(self) -> bool:
        return self.saved_brain is not None


def rank_fitness(f: float) -> float:
    """Non-finite fitness ranks last (SPEC row 20)."""
    return f if np.isfinite(f) else -np.inf


def initial_population(config: ExperimentConfig, seed: int, rng: np.random.Generator, innov_db: multineat.InnovationDatabase, first_id: int = 0) -> list[Individual]:
    """50 random genotypes (SPEC §4.2). With `shared_initial_population` they come from the original's
    stream, Python `Random(shared_seed)`: per robot a multineat seed, then a brain seed, so every run
    (and the published runs, for seed 42) starts from the same robots; otherwise from the run's `rng`."""
    sem = config.semantics
    out = []
    shared = random.Random(config.shared_seed) if sem.shared_initial_population else None
    for k in range(config.evolution.population_size):
        if shared is not None:
            genome = body_genotype.initial_genome(innov_db, shared.randint(0, 2**31))
            brain = brain_genotype.original_random_genotype(shared.randint(0, 2**63))
        else:
            genome = body_genotype.initial_genome(innov_db, body_genotype.draw_multineat_seed(rng))
            brain = brain_genotype.random_genotype(rng)
        if sem.body_crossover:
            genome = body_genotype.with_id(genome, first_id + k)
        out.append(Individual(first_id + k, 0, (), genome, develop(genome, sem.cppn_rule), brain))
    return out


def tournament(population: list[Individual], rng: np.random.Generator) -> int:
    """Binary tournament with replacement on final fitness; the first drawn wins ties (SPEC §4.3)."""
    a, b = (int(x) for x in rng.integers(0, len(population), size=2))
    fa, fb = rank_fitness(population[a].final_fitness), rank_fitness(population[b].final_fitness)
    return b if fb > fa else a


def select_parents(population: list[Individual], pairs: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    out = []
    for _ in range(pairs):
        first = tournament(population, rng)
        for _ in range(MAX_TOURNAMENT_TRIES):
            second = tournament(population, rng)
            if second != first:
                break
        else:
            raise RuntimeError("could not draw two distinct parents")
        out.append((first, second))
    return out


def reproduce(
    config: ExperimentConfig,
    population: list[Individual],
    pairs: list[tuple[int, int]],
    rng: np.random.Generator,
    innov_db: multineat.InnovationDatabase,
    generation: int,
    first_id: int,
) -> list[Individual]:
    """child = mutate(crossover(p1, p2)) for body and brain (SPEC §2.4-2.5, §3.7, §4.3)."""
    sem = config.semantics
    children = []
    for k, (i, j) in enumerate(pairs):
        p1, p2 = population[i], population[j]
        cid = first_id + k
        if sem.body_crossover:
            genome = body_genotype.crossover(  # NEAT's fitter parent: on final fitness, as the tournaments
                p1.genome, p2.genome, body_genotype.draw_multineat_seed(rng),
                rank_fitness(p1.final_fitness), rank_fitness(p2.final_fitness),
            )
        else:  # the reference: MultiNEAT returns parent 1 when both genomes share id 0
            genome = multineat.Genome(p1.genome)
        genome = body_genotype.mutate(genome, innov_db, body_genotype.draw_multineat_seed(rng))
        if sem.body_crossover:
            genome = body_genotype.with_id(genome, cid)
        if config.brain_reproduction == "asexual":
            key = "starting_fitness" if sem.asexual_parent_fitness == "starting" else "final_fitness"
            best = p1 if rank_fitness(getattr(p1, key)) >= rank_fitness(getattr(p2, key)) else p2
            brain = best.brain.copy()
        else:
            brain = brain_genotype.crossover(p1.brain, p2.brain, rng)
        brain = brain_genotype.mutate(brain, rng)
        children.append(Individual(cid, generation, (p1.id, p2.id), genome, develop(genome, sem.cppn_rule), brain))
    return children


def select_survivors(config: ExperimentConfig, parents: list[Individual], children: list[Individual]) -> list[Individual]:
    n = config.evolution.population_size
    if config.semantics.survivor_selection == "parents_plus_children":
        # The code: sort the parents by final fitness, reverse (later index first among ties), keep the
        # best n - offspring, then add every child.
        order = sorted(range(len(parents)), key=lambda i: rank_fitness(parents[i].final_fitness))[::-1]
        return [parents[i] for i in order[: n - len(children)]] + list(children)
    pool = list(parents) + list(children)  # (mu + lambda), stable: parents first among ties
    order = sorted(range(len(pool)), key=lambda i: -rank_fitness(pool[i].final_fitness))
    return [pool[i] for i in order[:n]]
