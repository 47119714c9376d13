"""RevDE as implemented (SPEC §5) and non-finite fitness handling (SPEC §0 row 20)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxevo.learn import RevDE, mixing_matrix, optimize, optimize_many, round_keys

D = 8


def sphere(center: jax.Array):
    """-|x - c|^2 over the last axis, for any leading batch shape."""
    return lambda x: -jnp.sum((jnp.asarray(x) - center) ** 2, axis=-1)


def full_mask(d: int = D) -> jax.Array:
    return jnp.ones(d, bool)


def prefix_mask(n: int, d: int = D) -> jax.Array:
    return jnp.arange(d) < n


class Recorder:
    """An evaluate_fn that records every batch it was given and the fitness it returned."""

    def __init__(self, fn):
        self.fn = fn
        self.batches: list[np.ndarray] = []
        self.fitness: list[np.ndarray] = []

    def __call__(self, x):
        f = self.fn(x)
        self.batches.append(np.asarray(x))
        self.fitness.append(np.asarray(f))
        return f


def initialised(strategy: RevDE, key, inherited, mask, fn):
    state, batch = strategy.init(key, inherited, mask)
    return strategy.tell(state, batch, fn(batch))


# ---- mixing matrix -------------------------------------------------------------------------------


def test_mixing_matrix_spec_numbers():
    np.testing.assert_array_equal(
        mixing_matrix(0.5), [[1, 0.5, -0.5], [-0.5, 0.75, 0.75], [0.75, -0.125, 0.375]]
    )
    assert np.linalg.det(mixing_matrix(0.5)) == pytest.approx(1.0)


@pytest.mark.parametrize("F", [0.5, 0.3, 1.2])
def test_mixing_matrix_equals_sequential_formulas(F):
    rng = np.random.default_rng(0)
    t0, t1, t2 = rng.normal(size=(3, 10, 5))
    y1 = t0 + F * (t1 - t2)
    y2 = t1 + F * (t2 - y1)
    y3 = t2 + F * (y1 - y2)
    y = np.einsum("ij,jpd->ipd", mixing_matrix(F), np.stack([t0, t1, t2]))
    np.testing.assert_allclose(y, np.stack([y1, y2, y3]), rtol=1e-12, atol=1e-12)


# ---- counts, shapes, initial population ----------------------------------------------------------


def test_assessment_count_and_batch_shapes():
    strategy = RevDE(num_params=D)
    assert strategy.num_assessments == 280
    assert strategy.batch_sizes == (10,) + (30,) * 9
    rec = Recorder(sphere(jnp.ones(D)))
    res, state = optimize(jax.random.key(0), jnp.zeros(D), full_mask(), rec)
    assert [b.shape for b in rec.batches] == [(10, D)] + [(30, D)] * 9
    assert int(state.num_assessments) == 280
    assert int(state.generation) == 10
    assert int(state.num_nonfinite) == 0
    assert res.best_params.shape == (D,)
    assert res.learning_curve.shape == (10,)


def test_initial_population_row0_exact_and_starting_fitness():
    strategy = RevDE(num_params=D)
    inherited = jax.random.normal(jax.random.key(1), (D,))
    state, batch = strategy.init(jax.random.key(2), inherited, full_mask())
    assert batch.shape == (10, D)
    np.testing.assert_array_equal(batch[0], inherited)
    # rows 1..9 are perturbed, with noise of std 0.5
    noise = np.asarray(batch[1:] - inherited)
    assert np.all(noise != 0)
    assert 0.3 < noise.std() < 0.7
    fitness = jnp.arange(10.0) - 20.0
    state = strategy.tell(state, batch, fitness)
    assert float(state.starting_fitness) == -20.0
    np.testing.assert_array_equal(state.population, batch)
    assert float(state.learning_curve[0]) == -11.0
    assert int(state.generation) == 1 and int(state.num_assessments) == 10


def test_starting_fitness_is_inherited_brain_through_optimize():
    inherited = jnp.linspace(-1, 1, D)
    rec = Recorder(sphere(jnp.zeros(D)))
    res, _ = optimize(jax.random.key(3), inherited, full_mask(), rec)
    np.testing.assert_array_equal(rec.batches[0][0], inherited)
    assert float(res.starting_fitness) == pytest.approx(float(sphere(jnp.zeros(D))(inherited)))
    assert float(res.starting_fitness) == float(rec.fitness[0][0])


def test_float64_inherited_brain_is_kept_bit_for_bit():
    # the original learned in numpy float64: a brain no candidate beats comes back exactly, including
    # values float32 cannot represent
    inherited = np.array([0.1, -1 / 3, 2.0**-30 + 1.0, 1e-9, np.pi, -0.7, 12.345678901, 0.0])
    peak = lambda x: -np.sum((np.asarray(x) - inherited) ** 2, -1)  # max exactly at the inherited brain
    rec = Recorder(peak)
    res, _ = optimize(jax.random.key(5), inherited, full_mask(), rec)
    assert rec.batches[0].dtype == np.float64
    np.testing.assert_array_equal(rec.batches[0][0], inherited)
    np.testing.assert_array_equal(np.asarray(res.best_params), inherited)
    assert float(res.starting_fitness) == float(res.final_fitness) == 0.0


def test_result_does_not_depend_on_padded_width():
    # the same robot, padded to 5 or 8 parameters (as it would be beside other robots of a batch or a
    # sweep), draws the same noise, permutations and crossover bits for its own 3 parameters
    inherited = np.array([0.3, -0.2, 0.9])
    center = np.array([1.0, -1.0, 0.5])
    results = []
    for d in (3, 5, D):
        pad = lambda x: np.pad(x, (0, d - 3))
        objective = lambda x: -np.sum((np.asarray(x)[..., :3] - center) ** 2, -1)
        res, _ = optimize(jax.random.key(6), pad(inherited), prefix_mask(3, d), objective)
        results.append(res)
        np.testing.assert_array_equal(np.asarray(res.best_params)[3:], 0.0)
    for res in results[1:]:
        np.testing.assert_array_equal(np.asarray(res.best_params)[:3], np.asarray(results[0].best_params))
        np.testing.assert_array_equal(res.learning_curve, results[0].learning_curve)
    assert float(results[0].final_fitness) > float(results[0].starting_fitness)


# ---- elitism -------------------------------------------------------------------------------------


def test_elitism_best_never_decreases_and_final_is_max_of_all():
    rng = np.random.default_rng(0)

    def noisy(x):  # a rugged objective, so plain improvement is not guaranteed per round
        x = np.asarray(x)
        return -np.sum(x**2, -1) + 3 * np.sin(5 * x).sum(-1) + rng.normal(size=x.shape[0])

    rec = Recorder(noisy)
    res, state = optimize(jax.random.key(4), 2 * jnp.ones(D), full_mask(), rec)
    curve = np.asarray(res.learning_curve)
    assert np.all(np.diff(curve) >= 0)
    all_fitness = np.concatenate(rec.fitness).astype(np.float64)
    assert all_fitness.shape == (280,)
    assert float(res.final_fitness) == all_fitness.max()
    assert curve[-1] == all_fitness.max()
    # the returned vector is the one that was assessed with that fitness
    all_x = np.concatenate(rec.batches)
    np.testing.assert_array_equal(res.best_params, all_x[np.argmax(all_fitness)])
    # the population's fitness is sorted descending after an iteration (truncation selection)
    assert np.all(np.diff(np.asarray(state.fitness)) <= 0)


def test_selection_is_mu_plus_lambda():
    strategy = RevDE(num_params=D)
    state = initialised(strategy, jax.random.key(5), jnp.zeros(D), full_mask(), lambda x: jnp.arange(10.0))
    state, cand = strategy.ask(state, jax.random.key(6))
    cand_fit = jnp.arange(30.0) - 25.0  # candidates 21..29 have fitness -4..4; 26..29 beat some incumbents
    new = strategy.tell(state, cand, cand_fit)
    merged_fit = np.concatenate([np.arange(10.0), np.asarray(cand_fit)])
    np.testing.assert_array_equal(new.fitness, np.sort(merged_fit)[::-1][:10])
    merged_x = np.concatenate([np.asarray(state.population), np.asarray(cand)])
    np.testing.assert_array_equal(new.population, merged_x[np.argsort(-merged_fit, kind="stable")[:10]])


# ---- crossover -----------------------------------------------------------------------------------


def _triplets_from_cr0(state, key):
    """With CR = 0 the candidates are exactly the triplet members; recover both permutations."""
    _, cand = RevDE(num_params=D, cross_prob=0.0).ask(state, key)
    cand, pop = np.asarray(cand), np.asarray(state.population)
    np.testing.assert_array_equal(cand[:10], pop)  # theta0 = population in order
    perms = []
    for block in (cand[10:20], cand[20:30]):
        perm = [int(np.flatnonzero((pop == row).all(1))[0]) for row in block]
        np.testing.assert_array_equal(block, pop[perm])
        perms.append(perm)
    return pop, perms


def test_crossover_extremes_cr0_parents_cr1_pure_mutants():
    strategy = RevDE(num_params=D)
    state = initialised(strategy, jax.random.key(7), jnp.ones(D), full_mask(), lambda x: jnp.zeros(10))
    key = jax.random.key(8)
    pop, (p1, p2) = _triplets_from_cr0(state, key)
    # the two permutations are genuine permutations and independent draws
    assert sorted(p1) == list(range(10)) and sorted(p2) == list(range(10))
    assert p1 != p2
    _, cand1 = RevDE(num_params=D, cross_prob=1.0).ask(state, key)
    t0, t1, t2 = pop, pop[p1], pop[p2]
    F = 0.5
    y1 = t0 + F * (t1 - t2)
    y2 = t1 + F * (t2 - y1)
    y3 = t2 + F * (y1 - y2)
    np.testing.assert_allclose(cand1, np.concatenate([y1, y2, y3]), rtol=1e-6, atol=1e-6)


def test_crossover_mixes_mutant_and_own_parent_elementwise():
    strategy = RevDE(num_params=64)
    state = initialised(strategy, jax.random.key(9), jnp.zeros(64), jnp.ones(64, bool), lambda x: jnp.zeros(10))
    key = jax.random.key(10)
    _, parents = RevDE(num_params=64, cross_prob=0.0).ask(state, key)
    _, mutants = RevDE(num_params=64, cross_prob=1.0).ask(state, key)
    _, cand = strategy.ask(state, key)
    cand, parents, mutants = map(np.asarray, (cand, parents, mutants))
    from_mutant = cand == mutants
    from_parent = cand == parents
    assert np.all(from_mutant | from_parent)
    distinct = mutants != parents
    frac = from_mutant[distinct].mean()
    assert 0.87 < frac < 0.93  # Bernoulli(0.9), 30 * 64 draws


# ---- masking -------------------------------------------------------------------------------------


def test_masked_entries_stay_zero_and_never_matter():
    mask = prefix_mask(5)
    inherited = jnp.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.0, 0.0, 0.0])
    garbage = inherited.at[5:].set(jnp.array([7.0, -3.0, 1e6]))
    fn = sphere(jnp.array([2.0, 2.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0]))

    rec = Recorder(fn)
    res, state = optimize(jax.random.key(11), inherited, mask, rec)
    for b in rec.batches:
        assert np.all(b[:, 5:] == 0)
    assert np.all(np.asarray(state.population)[:, 5:] == 0)
    assert np.all(np.asarray(res.best_params)[5:] == 0)

    # whatever the caller leaves in padded slots is ignored
    rec2 = Recorder(fn)
    res2, _ = optimize(jax.random.key(11), garbage, mask, rec2)
    for a, b in zip(rec.batches, rec2.batches):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(res.best_params, res2.best_params)
    assert float(res.final_fitness) == float(res2.final_fitness)


# ---- determinism ---------------------------------------------------------------------------------


def test_determinism_same_key_same_result_different_keys_differ():
    fn = sphere(jnp.ones(D))
    a, _ = optimize(jax.random.key(12), jnp.zeros(D), full_mask(), fn)
    b, _ = optimize(jax.random.key(12), jnp.zeros(D), full_mask(), fn)
    c, _ = optimize(jax.random.key(13), jnp.zeros(D), full_mask(), fn)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.best_params, c.best_params)
    assert float(a.final_fitness) != float(c.final_fitness)


# ---- non-finite fitness (SPEC §0 row 20) ---------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_candidates_never_selected_over_finite(bad):
    strategy = RevDE(num_params=D)
    state = initialised(strategy, jax.random.key(14), jnp.zeros(D), full_mask(), lambda x: -100.0 - jnp.arange(10.0))
    state, cand = strategy.ask(state, jax.random.key(15))
    fit = np.full(30, -1000.0, np.float32)  # all finite ones are worse than every incumbent
    fit[[0, 7, 29]] = bad
    new = strategy.tell(state, cand, jnp.asarray(fit))
    np.testing.assert_array_equal(new.population, state.population)
    np.testing.assert_array_equal(new.fitness, state.fitness)
    assert int(new.num_nonfinite) == 3
    assert np.all(np.isfinite(np.asarray(new.fitness)))
    assert float(strategy.result(new).final_fitness) == -100.0


def test_nan_only_candidate_never_becomes_best():
    strategy = RevDE(num_params=D)
    rng = np.random.default_rng(1)
    bad_rows = []

    def fn(x):
        x = np.asarray(x)
        f = -np.sum((x - 2.0) ** 2, -1)
        nan = rng.random(x.shape[0]) < 0.3  # about 30% of episodes "blow up"
        nan[0] = False
        f[nan] = np.nan
        bad_rows.extend(x[nan])
        return f

    res, state = optimize(jax.random.key(16), jnp.zeros(D), full_mask(), fn, strategy)
    assert np.isfinite(float(res.final_fitness))
    assert bad_rows and int(state.num_nonfinite) == len(bad_rows)
    for row in bad_rows:
        assert not np.array_equal(row, res.best_params)
    assert np.all(np.isfinite(np.asarray(res.learning_curve)))


def test_nonfinite_starting_fitness_is_minus_inf():
    strategy = RevDE(num_params=D)
    state, batch = strategy.init(jax.random.key(17), jnp.zeros(D), full_mask())
    state = strategy.tell(state, batch, jnp.array([np.nan] + [-1.0] * 9))
    assert float(state.starting_fitness) == -np.inf
    assert int(state.num_nonfinite) == 1
    assert float(state.learning_curve[0]) == -1.0


# ---- optimisation quality ------------------------------------------------------------------------


def test_improves_negative_sphere_from_far_start():
    center = 2.0 * jnp.ones(D)  # |c| = 5.7, about 11 sigma from the start
    keys = jax.random.split(jax.random.key(18), 16)
    res, _ = optimize_many(keys, jnp.zeros((16, D)), jnp.ones((16, D), bool), sphere(center))
    start = np.asarray(res.starting_fitness)
    final = np.asarray(res.final_fitness)
    np.testing.assert_allclose(start, -32.0)
    assert np.all(final > 0.85 * start)  # every robot improves a lot
    assert final.mean() > 0.7 * start.mean()
    # learning, not just the initial noise: the iterations beat the best initial row
    assert np.all(final > np.asarray(res.learning_curve)[:, 0] + 2.0)
    # optimize_many is the vmapped optimize: robot b gets what optimize(keys[b], ...) gives it
    for b in (0, 11):
        res_b, _ = optimize(keys[b], jnp.zeros(D), full_mask(), sphere(center))
        for x_many, x_b in zip(res, res_b):
            np.testing.assert_allclose(x_many[b], x_b, rtol=1e-6, atol=1e-6)


# ---- vmap and jit --------------------------------------------------------------------------------


def test_vmap_equals_per_robot_runs():
    strategy = RevDE(num_params=D)
    B = 3
    masks = jnp.stack([prefix_mask(8), prefix_mask(5), prefix_mask(2)])
    inherited = jnp.where(masks, jax.random.normal(jax.random.key(19), (B, D)), 0.0)
    centers = jnp.where(masks, jnp.array([[1.0], [2.0], [-1.0]]), 0.0)
    fn_b = lambda x: -jnp.sum((x - centers[:, None, :]) ** 2, -1)  # (B, n, D) -> (B, n)
    keys = jax.random.split(jax.random.key(20), B)
    rkeys = [round_keys(k, strategy.num_generations) for k in keys]

    # hand-driven vmapped run (jitted only to keep the test fast; vmap is what is under test), in
    # float64 as optimize runs RevDE
    v_init, v_ask, v_tell = (jax.jit(jax.vmap(f)) for f in (strategy.init, strategy.ask, strategy.tell))
    with jax.enable_x64(True):
        state, batch = v_init(jnp.stack([r[0] for r in rkeys]), jnp.asarray(inherited, jnp.float64), masks)
        assert batch.shape == (B, 10, D) and batch.dtype == jnp.float64
        state = v_tell(state, batch, fn_b(batch))
        for g in range(1, strategy.num_generations):
            state, batch = v_ask(state, jnp.stack([r[g] for r in rkeys]))
            assert batch.shape == (B, 30, D)
            state = v_tell(state, batch, fn_b(batch))
        res_v = jax.vmap(strategy.result)(state)
    np.testing.assert_array_equal(state.num_assessments, [280] * B)

    for b in range(B):
        res_b, state_b = optimize(keys[b], inherited[b], masks[b], sphere(centers[b]), strategy)
        for x_v, x_b in zip(res_v, res_b):
            np.testing.assert_allclose(x_v[b], x_b, rtol=1e-6, atol=1e-6)
        assert np.all(np.asarray(res_v.best_params[b])[~np.asarray(masks[b])] == 0)
        np.testing.assert_allclose(state.population[b], state_b.population, rtol=1e-6, atol=1e-6)


def test_jit_ask_tell_match_eager():
    strategy = RevDE(num_params=D)
    fn = sphere(jnp.ones(D))
    state = initialised(strategy, jax.random.key(21), jnp.zeros(D), full_mask(), fn)
    key = jax.random.key(22)
    s_e, c_e = strategy.ask(state, key)
    s_j, c_j = jax.jit(strategy.ask)(state, key)
    np.testing.assert_allclose(c_e, c_j, rtol=1e-6, atol=1e-7)  # jit may fuse the mixing into FMAs
    t_e = strategy.tell(s_e, c_e, fn(c_e))
    t_j = jax.jit(strategy.tell)(s_j, c_j, fn(c_j))
    for a, b in zip(jax.tree_util.tree_leaves(t_e), jax.tree_util.tree_leaves(t_j)):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    init_j = jax.jit(strategy.init)(key, jnp.zeros(D), full_mask())
    init_e = strategy.init(key, jnp.zeros(D), full_mask())
    np.testing.assert_array_equal(init_j[1], init_e[1])


def test_vmapped_steps_do_not_depend_on_the_batch_size():
    # a run's robots share a RevDE batch with its sweep's, padded to a power of two: a robot's
    # candidates must be the same bits in a batch of any size (a dot in the mixing was not)
    W = 32  # the width `learn` pads to (at D = 8 the dot happened to agree)
    strategy = RevDE(num_params=W)
    fn = jax.vmap(sphere(jnp.ones(W)))
    mask = full_mask(W).at[W - 7 :].set(False)
    inherited = jax.random.normal(jax.random.key(30), (W,))
    ask, tell = jax.jit(jax.vmap(strategy.ask)), jax.jit(jax.vmap(strategy.tell))

    def first_robot(B):
        with jax.enable_x64(True):
            keys = jnp.stack([jax.random.key(31)] * B)
            rep = lambda x: jnp.stack([jnp.asarray(x, jnp.float64)] * B)
            state, batch = jax.jit(jax.vmap(strategy.init))(keys, rep(inherited), jnp.stack([mask] * B))
            out = []
            for g in range(1, 4):
                state = tell(state, batch, fn(batch))
                state, batch = ask(state, jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, g))
                out.append(np.asarray(batch[0]))
            return np.stack(out)

    # (a batch of 1 may compile differently, XLA drops the unit axis; `learn` pads to at least 32)
    two = first_robot(2)
    for B in (3, 32, 64):
        np.testing.assert_array_equal(first_robot(B), two)


def test_bad_batch_size_and_shapes_rejected():
    strategy = RevDE(num_params=D)
    state, batch = strategy.init(jax.random.key(23), jnp.zeros(D), full_mask())
    with pytest.raises(ValueError):
        strategy.tell(state, batch[:7], jnp.zeros(7))
    with pytest.raises(AssertionError):
        strategy.init(jax.random.key(23), jnp.zeros(D + 1), full_mask())
    with pytest.raises(ValueError):
        RevDE(num_params=0)
