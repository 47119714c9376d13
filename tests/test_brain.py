"""Brain genotype, gene lookup, CPG network and the discrete CPG map (SPEC §3, §6)."""

import math

import numpy as np
import pytest

from mjxevo.body import ModuleType as T
from mjxevo.body import build_body
from mjxevo.brain import genotype as B
from mjxevo.brain.cpg import cpg_map, cpg_network, cpg_output, rk4_map, weight_matrix

GOLDEN_TARGETS = [
    [0.979085, 0.703066, 0.977469],
    [1, 0.613708, 1],
    [1, 0.518219, 0.865191],
    [1, 0.417551, 0.584312],
    [1, 0.312712, 0.210394],
]


def test_golden_cpg_ticks(golden):
    """SPEC §1.9: internal weights [1, -0.5, 2], connection 0.3, state pi/4, RK4 h = 0.2."""
    net = cpg_network(golden)
    assert net.connections == ((0, 2),)
    cpg = cpg_map(net, np.array([1.0, -0.5, 2.0, 0.3]), math.pi / 4, "clip")
    s = cpg.initial_state
    for k, expected in enumerate(GOLDEN_TARGETS):
        s = cpg.step(s)
        np.testing.assert_allclose(cpg.targets(s), expected, atol=1e-6)
        if k == 0:
            np.testing.assert_allclose(s[:3], [0.979085, 0.703066, 0.977469], atol=1e-6)
            np.testing.assert_allclose(s[3:], [0.608548, 0.859883, 0.427723], atol=1e-6)


def test_rk4_map_equals_explicit_rk4_stages():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(6, 6))
    s = rng.normal(size=6)
    h = 0.2
    k1 = w @ s
    k2 = w @ (s + h / 2 * k1)
    k3 = w @ (s + h / 2 * k2)
    k4 = w @ (s + h * k3)
    np.testing.assert_allclose(rk4_map(w) @ s, s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-12)


def test_weight_matrix_signs(golden):
    w = weight_matrix(cpg_network(golden), np.array([1.0, -0.5, 2.0, 0.3]))
    n = 3
    assert w[0, n] == 1.0 and w[n, 0] == -1.0 and w[1, n + 1] == -0.5 and w[2, n + 2] == 2.0
    assert w[0, 2] == 0.3 and w[2, 0] == -0.3  # coupling only between x neurons, antisymmetric
    assert np.count_nonzero(w) == 8
    np.testing.assert_array_equal(w, -w.T)


def test_uncoupled_oscillator_amplitude_and_instability():
    net = cpg_network(build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0)]))
    slow = cpg_map(net, np.array([1.0]), math.pi / 4, "clip")
    s = slow.initial_state
    radius = [np.hypot(*s)]
    for _ in range(50):
        s = slow.step(s)
        radius.append(np.hypot(*s))
    assert radius[0] == pytest.approx(math.sqrt(2) * math.pi / 4)
    assert all(b < a for a, b in zip(radius, radius[1:]))  # RK4 slightly damps below the limit
    fast = cpg_map(net, np.array([15.0]), math.pi / 4, "clip")  # |w h| = 3 > 2 sqrt 2: unstable
    s = fast.initial_state
    for _ in range(20):
        s = fast.step(s)
    assert np.hypot(*s) > 100


def test_cpg_output_clip_and_tanh():
    x = np.array([-3.0, -0.5, 0.0, 0.5, 3.0])
    np.testing.assert_array_equal(cpg_output(x, "clip"), [-1, -0.5, 0, 0.5, 1])
    np.testing.assert_allclose(cpg_output(x, "tanh"), np.tanh(x))
    with pytest.raises(ValueError, match="CPG output"):
        cpg_output(x, "relu")


def test_row_index_and_slot_table():
    assert B.GENOTYPE_LENGTH == 483 * 14 == 6762
    assert B.row_index((0, 0, 0)) == 242
    assert B.row_index((1, 0, 5)) == 243  # z dropped
    assert B.row_index((0, 1, 0)) == 264 and B.row_index((-9, -9, 0)) == 35 and B.row_index((9, 9, 0)) == 449
    offsets = {(dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if abs(dx) + abs(dy) <= 2}
    assert set(B.SLOT_OFFSETS) == offsets and len(B.SLOT_OFFSETS) == 13
    assert B.coupling_slot((1, 0)) == 1 and B.coupling_slot((0, 0)) == 13 and B.coupling_slot((-2, 0)) == 11
    with pytest.raises(ValueError, match="offset"):
        B.coupling_slot((2, 1))


def test_golden_gene_lookup(golden):
    layout = B.brain_layout(golden)
    assert layout.rows == (243, 240, 264)
    # connection (0, 2): p_l = (1, 0), p_h = (0, 1), offset (1, -1) -> slot 8, row max(243, 264)
    np.testing.assert_array_equal(layout.gene_indices, [243 * 14, 240 * 14, 264 * 14, 264 * 14 + 8])
    g = np.arange(B.GENOTYPE_LENGTH, dtype=float)
    np.testing.assert_array_equal(B.extract_params(layout, g), layout.gene_indices)


def test_write_back_round_trip_and_last_write_wins():
    # Front and back hinges (tree distance 2): 2 internal weights + 1 coupling.
    body = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.HINGE, 0, 2, 0)])
    layout = B.brain_layout(body)
    g = np.random.default_rng(1).normal(size=B.GENOTYPE_LENGTH)
    p = np.array([10.0, 20.0, 30.0])
    g2 = B.write_back(layout, g, p)
    np.testing.assert_array_equal(B.extract_params(layout, g2), p)
    changed = np.flatnonzero(g2 != g)
    np.testing.assert_array_equal(np.sort(changed), np.sort(layout.gene_indices))
    assert not np.shares_memory(g, g2)
    shared = B.BrainLayout(layout.network, layout.rows, np.array([5, 5, 7]))
    assert B.write_back(shared, g, p)[5] == 20.0  # the later parameter wins


# Two couplings of this body share a gene: (0, 2) and (0, 1) both map to 3417 (SPEC §3.4 quirk).
# Found among 600 random bodies (MultiNEAT LinkTries 32), 5 of which resolved such a collision
# differently in set order than in lexicographic order (3 of 600 with LinkTries 64). Parts: (type, parent, slot, rotation).
SHARED_COUPLING_BODY = [
    (T.CORE, -1, -1, 0), (T.BRICK, 0, 0, 1), (T.HINGE, 0, 3, 1), (T.BRICK, 0, 2, 1), (T.BRICK, 0, 1, 1),
    (T.HINGE, 1, 0, 1), (T.HINGE, 1, 2, 1), (T.HINGE, 1, 1, 1), (T.HINGE, 2, 0, 1), (T.HINGE, 3, 0, 1),
]


def test_connections_in_the_originals_set_order():
    """SPEC §3.3/§6: the parameter vector lists couplings in Python set iteration order, which decides
    the last write on a shared gene. The original's pair, `CpgPair(Cpg(lo), Cpg(hi))` of frozen
    dataclasses, hashes as the tuple ((lo,), (hi,)); the order below is CPython's for those hashes
    after the original's unions (hinge by hinge in DoF order), not the lexicographic one."""
    body = build_body(SHARED_COUPLING_BODY)
    net = cpg_network(body)
    assert net.connections == ((0, 2), (0, 1), (1, 2), (4, 5))
    layout = B.brain_layout(body)
    couplings = dict(zip(net.connections, layout.gene_indices[net.num_cpgs:].tolist()))
    assert couplings[(0, 2)] == couplings[(0, 1)] == 3417
    params = np.arange(1.0, net.num_params + 1)
    g = B.write_back(layout, np.zeros(B.GENOTYPE_LENGTH), params)
    assert g[3417] == params[net.num_cpgs + 1]  # (0, 1), later in set order, wins over (0, 2)
    from mjxevo.brain.cpg import _Cpg, _CpgPair

    assert hash(_CpgPair(_Cpg(0), _Cpg(2))) == hash(((0,), (2,)))


def test_connections_are_the_hinge_pairs_within_tree_distance_two():
    from mjxevo.body import develop
    from mjxevo.body import genotype as G

    rng = np.random.default_rng(7)
    db = G.innovation_database()
    for k in range(60):
        genome = G.random_initial_genome(rng, db)
        for _ in range(k % 4 * 3):
            genome = G.mutate(genome, db, G.draw_multineat_seed(rng))
        body = develop(genome, "argmin")
        dofs = body.dof_modules
        expected = {(i, j) for i in range(len(dofs)) for j in range(i + 1, len(dofs))
                    if body.tree_distance(dofs[i], dofs[j]) <= 2}
        net = cpg_network(body)
        assert len(net.connections) == len(expected) and set(net.connections) == expected


def test_write_back_rejects_wrong_shapes(golden):
    layout = B.brain_layout(golden)
    with pytest.raises(ValueError, match="6762"):
        B.extract_params(layout, np.zeros(440 * 14))
    with pytest.raises(ValueError, match="CPG parameters"):
        B.write_back(layout, np.zeros(B.GENOTYPE_LENGTH), np.zeros(3))


def test_operators_are_deterministic_and_have_the_right_statistics():
    g1 = B.random_genotype(np.random.default_rng(0))
    g2 = B.random_genotype(np.random.default_rng(1))
    assert abs(g1.mean()) < 0.05 and abs(g1.std() - 1) < 0.05
    np.testing.assert_array_equal(g1, B.random_genotype(np.random.default_rng(0)))
    np.testing.assert_array_equal(B.original_random_genotype(123), np.random.Generator(np.random.PCG64(123)).standard_normal(6762))

    child = B.crossover(g1, g2, np.random.default_rng(2))
    from_p2 = child == g2
    assert np.all(from_p2 | (child == g1))
    assert 0.45 < from_p2.mean() < 0.55
    np.testing.assert_array_equal(child, B.crossover(g1, g2, np.random.default_rng(2)))

    m = B.mutate(g1, np.random.default_rng(3))
    delta = (m - g1)[m != g1]
    assert 0.77 < delta.size / B.GENOTYPE_LENGTH < 0.83
    assert abs(delta.std() - 0.5) < 0.03
    assert np.array_equal(g1, B.random_genotype(np.random.default_rng(0)))  # parent untouched


def _pair(w):
    return np.array([[0.0, w], [-w, 0.0]])


@pytest.mark.parametrize("w", [5.0, 17.0, 25.0, 60.0])
def test_rollout_cpg_map_has_float64_range(w):
    """SPEC §3.6: the engines' float32 CPG map (rollout.cpg_advance) follows the CPU runner's float64 map
    for 300 ticks (a navigation episode): outputs to float32 rounding while float64 is finite, and ±inf
    and NaN (0·inf, from the uncoupled stable pair too) on the same ticks once it overflows (|ω| = 25:
    tick 232; 60: tick 106). A float32 state overflows far earlier (17: tick 76), which the map must not."""
    import jax
    import jax.numpy as jnp

    from mjxevo.sim.rollout import cpg_advance, cpg_split, cpg_value

    M = np.zeros((4, 4))
    M[np.ix_([0, 2], [0, 2])] = rk4_map(_pair(w))  # x0, y0: the fast oscillator
    M[np.ix_([1, 3], [1, 3])] = rk4_map(_pair(1.3))  # x1, y1: a slow one, |λ| = 1; NaN only through 0·inf
    Mp = np.zeros((6, 6))
    Mp[:4, :4] = M  # 2 padding entries, as the engine's batch has
    live = jnp.arange(6) < 4
    step = jax.jit(lambda m, e: cpg_advance(jnp.asarray(Mp, jnp.float32), m, e, live))
    m, e = cpg_split(jnp.asarray(np.r_[np.full(4, math.pi / 4), 0, 0], jnp.float32))
    s64 = np.full(4, math.pi / 4)
    s32 = s64.astype(np.float32)
    f32_overflow = None
    with np.errstate(all="ignore"):
        for tick in range(1, 301):
            m, e = step(m, e)
            s64 = M @ s64
            s32 = M.astype(np.float32) @ s32
            if f32_overflow is None and not np.all(np.isfinite(s32)):
                f32_overflow = tick
            got = np.asarray(cpg_value(m, e))
            assert np.all(got[4:] == 0)
            out, ref = cpg_output(got[:4], "clip"), cpg_output(s64, "clip")
            np.testing.assert_array_equal(np.isnan(out), np.isnan(ref), err_msg=f"tick {tick}")
            ok = ~np.isnan(ref)
            np.testing.assert_allclose(out[ok], ref[ok], atol=2e-5, err_msg=f"tick {tick}")
    if w > 14.2:  # the RK4 map grows: a plain float32 state overflows, float64 lasts
        assert f32_overflow is not None and f32_overflow < 240
    assert np.isnan(ref).any() == (w >= 25)
