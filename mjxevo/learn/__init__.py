"""Learning: RevDE, the per-robot CPG-weight learner (SPEC §5)."""

from mjxevo.learn.revde import (
    CROSS_PROB,
    INIT_SIGMA,
    NUM_GENERATIONS,
    POPULATION_SIZE,
    SCALING,
    RevDE,
    RevDEResult,
    RevDEState,
    mixing_matrix,
    optimize,
    optimize_many,
    round_keys,
    sanitize_fitness,
)

__all__ = [
    "CROSS_PROB",
    "INIT_SIGMA",
    "NUM_GENERATIONS",
    "POPULATION_SIZE",
    "SCALING",
    "RevDE",
    "RevDEResult",
    "RevDEState",
    "mixing_matrix",
    "optimize",
    "optimize_many",
    "round_keys",
    "sanitize_fitness",
]
