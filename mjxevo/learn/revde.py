"""RevDE, the per-robot brain learner, as a batched JAX optimiser (SPEC §5, §0 row 20).

Reversible differential evolution as the published code ran it: a learning population of 10 parameter
vectors started from the inherited brain (row 0 exact, rows 1-9 + N(0, 0.5)), then 9 iterations that
each make 30 candidates from random triplets with the reversible mutation matrix R, apply a Bernoulli(CR)
crossover with the triplet member each candidate came from, and keep the best 10 of the 40 ((mu+lambda),
elitist). That is 10 + 9 * 30 = 280 assessments per robot.

The design follows evosax: `RevDE` holds only static hyperparameters (Python numbers, so shapes are
static per compiled program), and `init` / `ask` / `tell` / `result` are pure functions over an
explicit, frozen `RevDEState`, with explicit typed PRNG keys. Fitness evaluation happens outside, between
`ask` and `tell`, so a host-side batched simulator can run the episodes of many robots at once; all four
functions can be `jax.vmap`-ed over robots and `jax.jit`-ed.

Robots with fewer than `num_params` CPG parameters are padded: the caller passes a boolean mask of the
valid entries. Padded entries are exactly 0 in every population row and every candidate, whatever the
caller passed there, so they never influence fitness or selection.

Non-finite fitness (NaN, +inf, -inf) is mapped to -inf before anything else looks at it (SPEC §0
row 20): such a candidate ranks last and is never best; the count is kept in `RevDEState.num_nonfinite`.

Precision and randomness. The original learned in numpy float64, so `optimize` and `optimize_many`
run every RevDE step in float64 (a local `jax.enable_x64` scope; the simulator between steps keeps its
own precision): row 0 is then the inherited vector bit for bit. Every random draw that touches
parameter column j comes from `fold_in(key, j)`, so a robot's draws do not depend on how far its
vector is padded, i.e. on which other robots (of its run or of other runs in a sweep) share its batch.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

POPULATION_SIZE = 10
NUM_GENERATIONS = 10
SCALING = 0.5
CROSS_PROB = 0.9
INIT_SIGMA = 0.5


def mixing_matrix(F: float) -> np.ndarray:
    """The 3 x 3 reversible-mutation matrix R of (y1, y2, y3) = R (theta0, theta1, theta2) (SPEC §5).

    It is the closed form of y1 = t0 + F(t1 - t2), y2 = t1 + F(t2 - y1), y3 = t2 + F(y1 - y2); its
    determinant is 1, which is what makes the mutation reversible.
    """
    F = float(F)
    return np.array(
        [
            [1.0, F, -F],
            [-F, 1.0 - F**2, F + F**2],
            [F + F**2, -F + F**2 + F**3, 1.0 - 2.0 * F**2 - F**3],
        ]
    )


@chex.dataclass(frozen=True)
class RevDEState:
    """Everything RevDE carries between `ask` and `tell` for one robot (a leading axis when vmapped).

    Attributes:
      population: (P, D) current learning population; padded columns are 0.
      fitness: (P,) fitness of `population`, non-finite mapped to -inf; -inf before the first `tell`.
      mask: (D,) bool, True where a parameter is real (not padding).
      starting_fitness: () fitness of row 0 of the initial population, i.e. of the inherited brain.
      learning_curve: (G,) best fitness so far after the initial batch and after each iteration
        (entries not reached yet are -inf).
      generation: () int32 generation counter as in the original: 0 before the initial `tell`,
        1 after it, +1 per iteration; learning is done when it equals G.
      num_assessments: () int32 number of fitness values told so far (280 when done).
      num_nonfinite: () int32 how many of them were non-finite (reported, SPEC §0 row 20).
    """

    population: jax.Array
    fitness: jax.Array
    mask: jax.Array
    starting_fitness: jax.Array
    learning_curve: jax.Array
    generation: jax.Array
    num_assessments: jax.Array
    num_nonfinite: jax.Array


class RevDEResult(NamedTuple):
    """What learning hands back to evolution (SPEC §5 "Returns")."""

    best_params: jax.Array  # (D,) best vector of the final population
    final_fitness: jax.Array  # () its fitness = max over all assessments (elitism)
    starting_fitness: jax.Array  # () fitness of the inherited brain
    learning_curve: jax.Array  # (G,) best-so-far after init and after each iteration


def sanitize_fitness(fitness: jax.Array) -> jax.Array:
    """Map every non-finite value (NaN, +inf, -inf) to -inf, so it ranks last (SPEC §0 row 20)."""
    return jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)


@dataclasses.dataclass(frozen=True)
class RevDE:
    """Static RevDE hyperparameters; hashable, so it can be a static argument of `jax.jit`.

    Attributes:
      num_params: D, the (padded) parameter-vector length of this compiled shape.
      popsize: P, learning population size (10).
      num_generations: G, generations counted as the original does (10 = init + 9 iterations).
      F: scaling factor of the differential mutation (0.5).
      cross_prob: CR, probability that a candidate element comes from the mutant (0.9).
      init_sigma: std of the noise added to rows 1..P-1 of the initial population (0.5).
    """

    num_params: int
    popsize: int = POPULATION_SIZE
    num_generations: int = NUM_GENERATIONS
    F: float = SCALING
    cross_prob: float = CROSS_PROB
    init_sigma: float = INIT_SIGMA

    def __post_init__(self) -> None:
        for name in ("num_params", "popsize", "num_generations"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"RevDE.{name} must be a positive Python int, got {value!r}")
        if not 0.0 <= float(self.cross_prob) <= 1.0:
            raise ValueError(f"RevDE.cross_prob must lie in [0, 1], got {self.cross_prob!r}")
        if float(self.init_sigma) < 0.0:
            raise ValueError(f"RevDE.init_sigma must be >= 0, got {self.init_sigma!r}")

    # ---- static sizes -------------------------------------------------------------------------
    @property
    def num_candidates(self) -> int:
        """Candidates per iteration: one y1, y2, y3 per triplet (30)."""
        return 3 * self.popsize

    @property
    def num_iterations(self) -> int:
        """Iterations after the initial batch: the loop runs while generation != G (9)."""
        return self.num_generations - 1

    @property
    def num_assessments(self) -> int:
        """Fitness evaluations per robot: P + (G - 1) * 3P (280)."""
        return self.popsize + self.num_iterations * self.num_candidates

    @property
    def batch_sizes(self) -> tuple[int, ...]:
        """Sizes of the successive batches `ask` returns: [10, 30, ..., 30]."""
        return (self.popsize,) + (self.num_candidates,) * self.num_iterations

    # ---- pure functions -----------------------------------------------------------------------
    def init(self, key: jax.Array, inherited: jax.Array, mask: jax.Array) -> tuple[RevDEState, jax.Array]:
        """Start learning from the inherited brain; returns the state and the first batch (P, D).

        Row 0 is the inherited vector unchanged, so its fitness is the inherited brain's (the starting
        fitness); rows 1..P-1 explore around it. Padded entries are forced to 0.
        """
        P, D = self.popsize, self.num_params
        inherited = jnp.asarray(inherited, dtype=float)
        mask = jnp.asarray(mask)
        chex.assert_shape(inherited, (D,))
        chex.assert_shape(mask, (D,))
        chex.assert_type(mask, bool)
        inherited = jnp.where(mask, inherited, 0.0)
        normal = jax.vmap(lambda k: jax.random.normal(k, (P - 1,), dtype=inherited.dtype))
        noise = self.init_sigma * normal(_column_keys(key, D)).T
        population = jnp.concatenate([inherited[None], inherited[None] + jnp.where(mask, noise, 0.0)])
        neg_inf = jnp.asarray(-jnp.inf, dtype=inherited.dtype)
        state = RevDEState(
            population=population,
            fitness=jnp.full((P,), neg_inf),
            mask=mask,
            starting_fitness=neg_inf,
            learning_curve=jnp.full((self.num_generations,), neg_inf),
            generation=jnp.zeros((), jnp.int32),
            num_assessments=jnp.zeros((), jnp.int32),
            num_nonfinite=jnp.zeros((), jnp.int32),
        )
        return state, population

    def ask(self, state: RevDEState, key: jax.Array) -> tuple[RevDEState, jax.Array]:
        """Make the 3P candidates of one iteration: [all y1; all y2; all y3] after crossover.

        theta0 is the population in order, theta1/theta2 are it under two independent permutations
        (a triplet may repeat members). Each mutant is crossed element-wise, with probability CR of
        keeping the mutant, with the triplet member it came from. No bounds, no clipping. The state
        is returned unchanged (all randomness comes from `key`), for evosax-style symmetry.
        """
        P, D = self.popsize, self.num_params
        chex.assert_shape(state.population, (P, D))
        perm1, perm2, take_mutant = self._ask_randomness(key)
        theta0 = state.population
        theta1 = theta0[perm1]
        theta2 = theta0[perm2]
        thetas = jnp.stack([theta0, theta1, theta2])  # (3, P, D)
        R = np.asarray(mixing_matrix(self.F))
        # written out, not a matmul: a dot's summation order depends on the batch it is vmapped over
        r = [[float(x) for x in row] for row in R]  # Python floats: weakly typed, theta0's dtype
        y = jnp.stack([r[i][0] * theta0 + r[i][1] * theta1 + r[i][2] * theta2 for i in range(3)]).reshape(3 * P, D)
        parents = thetas.reshape(3 * P, D)
        candidates = jnp.where(state.mask, jnp.where(take_mutant, y, parents), 0.0)
        chex.assert_shape(candidates, (self.num_candidates, D))
        return state, candidates

    def _ask_randomness(self, key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Two independent uniform permutations of range(P) and the (3P, D) Bernoulli(CR) mask.

        A permutation is the stable argsort of P i.i.d. 32-bit words (ties have probability ~1e-8);
        an element takes the mutant iff its 23-bit uniform is < CR, as `jax.random.bernoulli` does.
        Column j of the mask comes from its own key, so it does not depend on D.
        """
        P, D = self.popsize, self.num_params
        perm_key, cross_key = jax.random.split(key)
        bits = jax.random.bits(perm_key, (2 * P,), jnp.uint32)
        perm1 = jnp.argsort(bits[:P], stable=True)
        perm2 = jnp.argsort(bits[P:], stable=True)
        column_bits = jax.vmap(lambda k: jax.random.bits(k, (3 * P,), jnp.uint32))(_column_keys(cross_key, D))
        uniform = (column_bits.T >> 9).astype(jnp.float32) * np.float32(2.0**-23)  # (3P, D) in [0, 1)
        take_mutant = uniform < np.float32(self.cross_prob)
        return perm1, perm2, take_mutant

    def tell(self, state: RevDEState, candidates: jax.Array, fitness: jax.Array) -> RevDEState:
        """Record the fitness of a batch: the initial one (P rows) or an iteration's (3P rows).

        The initial batch becomes the population as it is, and its row 0 gives the starting fitness.
        An iteration's batch is merged with the population and the best P of the 4P are kept
        (elitist, so the best fitness never decreases). Which case applies is decided by the static
        batch size. Ties keep the incumbents first (stable top-k), then candidates in batch order.
        """
        P, D = self.popsize, self.num_params
        n = candidates.shape[0]
        chex.assert_shape(candidates, (n, D))
        chex.assert_shape(fitness, (n,))
        candidates = jnp.where(state.mask, jnp.asarray(candidates, state.population.dtype), 0.0)
        fitness = jnp.asarray(fitness, state.fitness.dtype)
        nonfinite = jnp.sum(~jnp.isfinite(fitness)).astype(jnp.int32)
        fitness = sanitize_fitness(fitness)
        if n == P:  # initial batch
            population, pop_fitness = candidates, fitness
            starting_fitness = fitness[0]
        elif n == self.num_candidates:  # one iteration: (mu + lambda) truncation
            merged = jnp.concatenate([state.population, candidates])
            merged_fitness = jnp.concatenate([state.fitness, fitness])
            pop_fitness, keep = jax.lax.top_k(merged_fitness, P)
            population = merged[keep]
            starting_fitness = state.starting_fitness
        else:
            raise ValueError(f"RevDE.tell: expected a batch of {P} (initial) or {self.num_candidates} candidates, got {n}")
        return state.replace(
            population=population,
            fitness=pop_fitness,
            starting_fitness=starting_fitness,
            learning_curve=state.learning_curve.at[state.generation].set(jnp.max(pop_fitness), mode="drop"),
            generation=state.generation + 1,
            num_assessments=state.num_assessments + n,
            num_nonfinite=state.num_nonfinite + nonfinite,
        )

    def result(self, state: RevDEState) -> RevDEResult:
        """The learned brain: the best of the final population, whose fitness is the best ever seen."""
        chex.assert_shape(state.population, (self.popsize, self.num_params))
        best = jnp.argmax(state.fitness)
        return RevDEResult(
            best_params=state.population[best],
            final_fitness=state.fitness[best],
            starting_fitness=state.starting_fitness,
            learning_curve=state.learning_curve,
        )


def _column_keys(key: jax.Array, num_columns: int) -> jax.Array:
    """One key per parameter column: fold_in(key, j), the same for column j at any padded width."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, jnp.arange(num_columns))


# Module-level jitted entry points with the (hashable) strategy static, so compiled programs are cached
# across calls instead of being rebuilt for every bound method.
@functools.partial(jax.jit, static_argnums=0)
def _init(strategy: RevDE, key: jax.Array, inherited: jax.Array, mask: jax.Array) -> tuple[RevDEState, jax.Array]:
    return strategy.init(key, inherited, mask)


@functools.partial(jax.jit, static_argnums=0)
def _ask(strategy: RevDE, state: RevDEState, key: jax.Array) -> tuple[RevDEState, jax.Array]:
    return strategy.ask(state, key)


@functools.partial(jax.jit, static_argnums=0)
def _tell(strategy: RevDE, state: RevDEState, candidates: jax.Array, fitness: jax.Array) -> RevDEState:
    return strategy.tell(state, candidates, fitness)


@functools.partial(jax.jit, static_argnums=0)
def _init_many(strategy: RevDE, keys: jax.Array, inherited: jax.Array, mask: jax.Array) -> tuple[RevDEState, jax.Array]:
    return jax.vmap(strategy.init)(keys, inherited, mask)


@functools.partial(jax.jit, static_argnums=0)
def _ask_many(strategy: RevDE, state: RevDEState, keys: jax.Array) -> tuple[RevDEState, jax.Array]:
    return jax.vmap(strategy.ask)(state, keys)


@functools.partial(jax.jit, static_argnums=0)
def _tell_many(strategy: RevDE, state: RevDEState, candidates: jax.Array, fitness: jax.Array) -> RevDEState:
    return jax.vmap(strategy.tell)(state, candidates, fitness)


@functools.partial(jax.jit, static_argnums=0)
def _result_many(strategy: RevDE, state: RevDEState) -> RevDEResult:
    return jax.vmap(strategy.result)(state)


_fold_in_many = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))


def round_keys(key: jax.Array, num_generations: int) -> list[jax.Array]:
    """The key of each ask/tell round: round 0 (init) and rounds 1..G-1 (iterations), via fold_in.

    Spelled out so that a caller driving init/ask/tell by hand (in float64, inside
    `jax.enable_x64(True)`) reproduces `optimize` exactly.
    """
    return [jax.random.fold_in(key, g) for g in range(num_generations)]


def _learn(strategy: RevDE, init, ask, tell, result, round_key, inherited, mask, evaluate_fn):
    """The G ask/evaluate/tell rounds of `optimize` and `optimize_many`: RevDE's steps in float64,
    `evaluate_fn` between them outside that scope, on float64 numpy candidates."""
    with jax.enable_x64(True):
        state, batch = init(strategy, round_key(0), jnp.asarray(inherited, jnp.float64), jnp.asarray(mask))
    for g in range(1, strategy.num_generations + 1):
        fitness = evaluate_fn(np.asarray(batch))
        with jax.enable_x64(True):
            state = tell(strategy, state, batch, jnp.asarray(fitness))
            if g < strategy.num_generations:
                state, batch = ask(strategy, state, round_key(g))
    with jax.enable_x64(True):
        return result(state), state


def optimize(
    key: jax.Array,
    inherited: jax.Array,
    mask: jax.Array,
    evaluate_fn: Callable[[np.ndarray], jax.Array | np.ndarray],
    strategy: RevDE | None = None,
) -> tuple[RevDEResult, RevDEState]:
    """Learn one robot's brain: 10 ask/evaluate/tell rounds in a Python loop, RevDE in float64.

    `evaluate_fn(candidates (n, D) float64 numpy) -> fitness (n,)` runs on the host between jitted
    steps, outside the float64 scope, so it may call any batched simulator. Returns the result and the
    final state (assessment and non-finite counts live there).
    """
    strategy = strategy if strategy is not None else RevDE(num_params=int(np.shape(inherited)[-1]))
    keys = round_keys(key, strategy.num_generations)
    return _learn(strategy, _init, _ask, _tell, strategy.result, keys.__getitem__, inherited, mask, evaluate_fn)


def optimize_many(
    keys: jax.Array,
    inherited: jax.Array,
    mask: jax.Array,
    evaluate_fn: Callable[[np.ndarray], jax.Array | np.ndarray],
    strategy: RevDE | None = None,
) -> tuple[RevDEResult, RevDEState]:
    """Learn B robots at once: the vmapped version of `optimize`, one batched evaluation per round.

    `keys` (B,), `inherited` (B, D), `mask` (B, D); `evaluate_fn(candidates (B, n, D)) -> (B, n)`.
    Robot b gets exactly what `optimize(keys[b], inherited[b], mask[b], ...)` would give it, at any
    padded width D.
    """
    B = int(np.shape(inherited)[0])
    strategy = strategy if strategy is not None else RevDE(num_params=int(np.shape(inherited)[-1]))
    chex.assert_shape(keys, (B,))
    chex.assert_shape([np.asarray(inherited), np.asarray(mask)], (B, strategy.num_params))
    return _learn(strategy, _init_many, _ask_many, _tell_many, functools.partial(_result_many, strategy),
                  lambda g: _fold_in_many(keys, g), inherited, mask, evaluate_fn)
