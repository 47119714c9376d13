"""Tasks and fitness (SPEC §7) against hand-computed values, for both semantics profiles."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxevo import tasks
from mjxevo.config import ConfigError, semantics

R2 = math.sqrt(2.0)  # d_1 = |P1 − P0| = d_2 = |P2 − P1| = √2
RULES = ("square", "distance")


def nav(points, rule="square"):
    return float(tasks.navigation_fitness(np.asarray(points, dtype=float), reached_rule=rule))


def count(points, rule="square"):
    return int(tasks.navigation_reached_count(np.asarray(points, dtype=float), reached_rule=rule))


# --- quaternion helpers, MuJoCo order (w, x, y, z) ----------------------------------------------
def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def qaxis(axis, angle):
    axis = np.asarray(axis, dtype=float)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis / np.linalg.norm(axis)])


def qz(a):
    return qaxis((0, 0, 1), a)


def qx(a):
    return qaxis((1, 0, 0), a)


def rot(quats, sign="clockwise"):
    return float(tasks.rotation_fitness(np.asarray(quats), sign=sign))


# --- target_reached ------------------------------------------------------------------------------
def test_target_reached_square_vs_distance():
    pts = np.array([
        [1.0, -1.0],  # centre: inside both
        [1.09, -1.09],  # |dx| = |dy| = 0.09 < 0.1, but distance 0.09·√2 ≈ 0.127 > 0.1
        [1.07, -0.93],  # distance 0.07·√2 ≈ 0.0990 < 0.1: inside both
        [1.0, -1.2],  # |dy| = 0.2: outside both
        [0.95, -1.0],  # distance 0.05: inside both
    ])
    sq = tasks.target_reached(pts, (1.0, -1.0), "square")
    di = tasks.target_reached(pts, (1.0, -1.0), "distance")
    assert sq.tolist() == [True, True, True, False, True]
    assert di.tolist() == [True, False, True, False, True]
    # (..., 3) positions: z is ignored
    assert bool(tasks.target_reached(np.array([1.0, -1.0, 5.0]), (1.0, -1.0), "distance"))
    with pytest.raises(ConfigError, match="circle"):
        tasks.target_reached(pts, (1.0, -1.0), "circle")


# --- navigation fitness --------------------------------------------------------------------------
@pytest.mark.parametrize("rule", RULES)
def test_straight_towards_p1_stopping_short(rule):
    # (0,0) → (0.5,−0.5) in 5 equal steps: k = 0, P_T = (0.5,−0.5), L = √0.5
    # F = |P1 − P0| − |P1 − P_T| − 0.1·L = √2 − √0.5 − 0.1·√0.5 = 0.9·√0.5 ≈ 0.636396
    pts = np.linspace([0.0, 0.0], [0.5, -0.5], 6)
    assert count(pts, rule) == 0
    assert nav(pts, rule) == pytest.approx(0.9 * math.sqrt(0.5), abs=1e-12)


@pytest.mark.parametrize("rule", RULES)
def test_straight_away(rule):
    # (0,0) → (−1, 1): k = 0, |P1 − P_T| = |(2, −2)| = 2√2, L = √2
    # F = √2 − 2√2 − 0.1·√2 = −1.1·√2 ≈ −1.555635
    pts = np.linspace([0.0, 0.0], [-1.0, 1.0], 11)
    assert nav(pts, rule) == pytest.approx(-1.1 * R2, abs=1e-12)


@pytest.mark.parametrize("rule", RULES)
def test_standing_still(rule):
    # k = 0, P_T = P0, L = 0: F = √2 − √2 − 0 = 0
    assert nav(np.zeros((301, 2)), rule) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("rule", RULES)
def test_both_targets_then_wander_is_not_penalised(rule):
    # P1 at sample 2, P2 at sample 4; each step is √0.5, so L_2 = cum[4] = 4·√0.5 = 2√2
    # F = d1 + d2 − 0.1·L_2 = 2√2 − 0.2√2 = 1.8·√2 ≈ 2.545584 (the paper's maximum)
    path = [[0, 0], [0.5, -0.5], [1, -1], [0.5, -1.5], [0, -2]]
    wander = [[0, -3], [5, 5], [-7, 2]]
    assert count(path + wander, rule) == 2
    assert nav(path + wander, rule) == pytest.approx(1.8 * R2, abs=1e-12)
    assert nav(path, rule) == pytest.approx(1.8 * R2, abs=1e-12)


@pytest.mark.parametrize("rule", RULES)
def test_one_target_reached(rule):
    # (0,0) → (1,−1) → (1,−1.5): k = 1 (P1 at sample 1), P_T = (1,−1.5), L = √2 + 0.5
    # F = d1 + (|P2 − P1| − |P2 − P_T|) − 0.1·L = √2 + √2 − √(1 + 0.25) − 0.1·(√2 + 0.5)
    #   ≈ 2.828427 − 1.118034 − 0.191421 = 1.518972
    pts = [[0, 0], [1, -1], [1, -1.5]]
    assert count(pts, rule) == 1
    assert nav(pts, rule) == pytest.approx(2 * R2 - math.sqrt(1.25) - 0.1 * (R2 + 0.5), abs=1e-12)


def test_edge_of_square_outside_circle():
    # Sample (1.09, −1.09) is in P1's square, not in its disc. L = 1.09·√2.
    pts = [[0, 0], [1.09, -1.09]]
    # square: k = 1, |P2 − P_T| = |(−1.09, −0.91)| = √(1.1881 + 0.8281) = √2.0162
    #   F = √2 + √2 − √2.0162 − 0.1·1.09·√2 ≈ 2.828427 − 1.419930 − 0.154149 = 1.254349
    assert count(pts, "square") == 1
    assert nav(pts, "square") == pytest.approx(2 * R2 - math.sqrt(2.0162) - 0.109 * R2, abs=1e-12)
    # distance: k = 0, |P1 − P_T| = 0.09·√2
    #   F = √2 − 0.09·√2 − 0.109·√2 = 0.801·√2 ≈ 1.132785
    assert count(pts, "distance") == 0
    assert nav(pts, "distance") == pytest.approx(0.801 * R2, abs=1e-12)


@pytest.mark.parametrize("rule", RULES)
def test_targets_count_only_in_order(rule):
    # P2 visited first does not count; P1 at sample 2 → k = 1, P_T = P1, L = 2 + √2
    # F = √2 + (√2 − |P2 − P1| = √2 − √2 = 0) − 0.1·(2 + √2) = 0.9·√2 − 0.2 ≈ 1.072792
    pts = [[0, 0], [0, -2], [1, -1]]
    assert count(pts, rule) == 1
    assert nav(pts, rule) == pytest.approx(0.9 * R2 - 0.2, abs=1e-12)
    # P1 then P2 on consecutive samples: k = 2, L_2 = 2√2, F = 1.8·√2
    pts = [[0, 0], [1, -1], [0, -2]]
    assert count(pts, rule) == 2
    assert nav(pts, rule) == pytest.approx(1.8 * R2, abs=1e-12)


def test_path_penalty_uses_whole_path_when_incomplete():
    # Wiggle in place then stop at P1 + (0, −0.5) far from P2's box: k = 1.
    # Path: (0,0) → (1,−1) [√2] → (1,−1.5) [0.5] → (1,−1) [0.5] → (1,−1.5) [0.5]: L = √2 + 1.5
    # F = √2 + √2 − √1.25 − 0.1·(√2 + 1.5)
    pts = [[0, 0], [1, -1], [1, -1.5], [1, -1], [1, -1.5]]
    assert nav(pts) == pytest.approx(2 * R2 - math.sqrt(1.25) - 0.1 * (R2 + 1.5), abs=1e-12)


def test_xyz_positions_accepted():
    pts2 = np.array([[0, 0], [0.5, -0.5], [1, -1], [0.5, -1.5], [0, -2]], dtype=float)
    pts3 = np.concatenate([pts2, np.full((5, 1), 0.03)], axis=1)
    assert nav(pts3) == nav(pts2)


# --- steering -------------------------------------------------------------------------------------
def test_classify_sides():
    is_left, is_right = tasks.classify_sides(np.array([0.079, -0.079, 0.0, 1e-9, -0.0]))
    assert is_left.tolist() == [True, False, False, True, False]
    assert is_right.tolist() == [False, True, False, False, False]


def test_wrap_angle():
    pi = math.pi
    got = tasks.wrap_angle(np.array([0.0, pi, -pi, 1.5 * pi, -1.5 * pi, 0.25 * pi]))
    np.testing.assert_allclose(got, [0.0, -pi, -pi, -0.5 * pi, 0.5 * pi, 0.25 * pi], atol=1e-12)


SIDES = (np.array([True, False, False]), np.array([False, True, False]))  # joint 0 left, 1 right, 2 neither
JOINTS = np.array([0.8, -0.6, 0.4])


def steer(index, core):
    return tasks.steer(JOINTS, index, np.asarray(core, dtype=float), *SIDES)


def test_steer_on_the_line_gain_one():
    # core (0.5,−0.5) on the leg to P1: atan2(a) = atan2(b) = −π/4, θ = 0 ≥ 0 → right joints × g,
    # g = ((π − 0)/π)^7 = 1: nothing changes.
    np.testing.assert_allclose(steer(0, [0.5, -0.5]), JOINTS, atol=1e-15)


def test_steer_at_start():
    # a = (0,0): atan2(0,0) = 0; b = (1,−1): −π/4; θ = π/4 ≥ 0 → right × ((3π/4)/π)^7 = 0.75^7
    np.testing.assert_allclose(steer(0, [0.0, 0.0]), [0.8, -0.6 * 0.75**7, 0.4], atol=1e-15)


def test_steer_quarter_turns():
    # core (0.5,0.5): atan2 = π/4, θ = π/4 − (−π/4) = +π/2 → right joints × (1/2)^7 = 0.0078125
    np.testing.assert_allclose(steer(0, [0.5, 0.5]), [0.8, -0.6 * 0.5**7, 0.4], atol=1e-15)
    # core (−0.5,−0.5): atan2 = −3π/4, θ = −3π/4 + π/4 = −π/2 → left joints × (1/2)^7
    np.testing.assert_allclose(steer(0, [-0.5, -0.5]), [0.8 * 0.5**7, -0.6, 0.4], atol=1e-15)


def test_steer_second_leg_wraps():
    # Leg P1 → P2: b = (−1,−1), atan2 = −3π/4. core (0.5,−0.5): a = (−0.5, 0.5), atan2 = 3π/4.
    # Raw θ = 3π/2, wrapped to −π/2 → left joints × 0.5^7 (unwrapped would give (−0.5)^7 on the right).
    np.testing.assert_allclose(steer(1, [0.5, -0.5]), [0.8 * 0.5**7, -0.6, 0.4], atol=1e-14)
    # core (0.5,−1.5) lies on the leg: θ = 0 → unchanged
    np.testing.assert_allclose(steer(1, [0.5, -1.5]), JOINTS, atol=1e-15)


def test_steer_after_both_reached_unchanged():
    for core in ([0.5, 0.5], [-3.0, 2.0], [0.0, 0.0]):
        np.testing.assert_array_equal(steer(2, core), JOINTS)


def test_steer_keeps_dtype():
    out = tasks.steer(JOINTS.astype(np.float32), 0, np.array([0.5, 0.5]), *SIDES)
    assert out.dtype == np.float32


@pytest.mark.parametrize("rule", RULES)
def test_advance_target(rule):
    adv = functools.partial(tasks.advance_target, reached_rule=rule)
    assert int(adv(0, (0.0, 0.0))) == 0
    assert int(adv(0, (1.05, -0.95))) == 1  # inside P1 under both rules
    assert int(adv(0, (0.0, -2.0))) == 0  # P2 is not the current target yet
    assert int(adv(1, (1.0, -1.0))) == 1  # only the current target (P2) is tested
    assert int(adv(1, (0.02, -1.97))) == 2
    assert int(adv(2, (0.0, -2.0))) == 2  # stays at N
    assert int(adv(2, (1.0, -1.0))) == 2
    # edge of the square, outside the disc
    assert int(adv(0, (1.09, -1.09))) == (1 if rule == "square" else 0)


# --- rotation fitness -----------------------------------------------------------------------------
def test_axis_vectors_match_rotation_matrix():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy is scalar-last
    vi, vj, vk = tasks.rotation_axis_vectors(q)
    np.testing.assert_allclose(vi, np.stack([r[:, 2, 2], -r[:, 1, 2], r[:, 0, 2]], -1), atol=1e-12)
    np.testing.assert_allclose(vj, np.stack([r[:, 2, 1], -r[:, 1, 1], r[:, 0, 1]], -1), atol=1e-12)
    np.testing.assert_allclose(vk, np.stack([-r[:, 2, 0], r[:, 1, 0], -r[:, 0, 0]], -1), atol=1e-12)


def yaw_series(yaws, pre=(1.0, 0.0, 0.0, 0.0)):
    return np.stack([qmul(qz(a), pre) for a in yaws])


def test_synthetic_check_from_spec():
    # SPEC §7.2: +5.0 rad of CCW yaw in 0.1 rad steps (51 samples, 50 increments). The two dropped
    # samples lose the first 2 increments: 48 remain, each −0.1 in the code's sign → −4.8.
    ccw = yaw_series(0.1 * np.arange(51))
    assert rot(ccw, "clockwise") == pytest.approx(-4.8, abs=1e-12)
    assert rot(ccw, "counterclockwise") == pytest.approx(4.8, abs=1e-12)
    cw = yaw_series(-0.1 * np.arange(51))
    assert rot(cw, "clockwise") == pytest.approx(4.8, abs=1e-12)
    assert rot(cw, "counterclockwise") == pytest.approx(-4.8, abs=1e-12)


def test_yaw_with_reference_start_and_30s_episode():
    # reference start: yawed 180° (w = 0, z = 1); does not change the increments.
    start = np.array([0.0, 0.0, 0.0, 1.0])
    # 30 s, 151 samples, +5 rad uniformly: step 5/150; 148 increments remain → −5·148/150 ≈ −4.933333
    q = yaw_series(np.linspace(0.0, 5.0, 151), pre=start)
    assert rot(q) == pytest.approx(-5.0 * 148 / 150, abs=1e-12)
    assert rot(q, "counterclockwise") == pytest.approx(5.0 * 148 / 150, abs=1e-12)


def test_unnormalised_quaternions():
    q = yaw_series(0.1 * np.arange(51)) * 3.0
    assert rot(q) == pytest.approx(-4.8, abs=1e-12)


def test_tipping_stops_the_sum():
    # Yaw 0.1·i (i = 0..20); samples 10..14 also rolled 60° about body x, so body y's vertical part is
    # sin 60° ≈ 0.866 > 0.7071. Axis at sample 2 (upright): |vi.x| = 1, |vj.x| = |vk.x| = 0 → vj.
    # Pairs (2,3) … (9,10) count (their first vector is upright): 8 × (−0.1) = −0.8. The pair starting
    # at sample 10 stops the sum, and righting itself at sample 15 does not resume it.
    yaws = 0.1 * np.arange(21)
    q = np.stack([qmul(qz(a), qx(math.radians(60))) if 10 <= i <= 14 else qz(a) for i, a in enumerate(yaws)])
    assert rot(q) == pytest.approx(-0.8, abs=1e-12)
    assert rot(q, "counterclockwise") == pytest.approx(0.8, abs=1e-12)


def test_rolled_from_sample_two_uses_body_x():
    # The three vertical parts are an orthonormal column, so the most horizontal one is at most
    # 1/√3 < sin(π/4): the chosen axis is never tipped at the first remaining sample.
    # Rolled 60° about body x from sample 2 on: |vi.x| = cos 60° = 0.5, |vj.x| = sin 60° ≈ 0.866,
    # |vk.x| = 0 → vk (body x), which stays horizontal: samples 2..9 give 7 increments of −0.1 = −0.7.
    yaws = 0.1 * np.arange(10)
    q = np.stack([qz(a) if i < 2 else qmul(qz(a), qx(math.radians(60))) for i, a in enumerate(yaws)])
    assert rot(q) == pytest.approx(-0.7, abs=1e-12)


def test_axis_choice_lying_on_side_ties_go_to_vi():
    # R = Rz(ψ)·Rx(90°)·Rz(φ): body z = Rz(ψ)(0,−1,0) (horizontal, independent of φ),
    # body x = Rz(ψ)(cos φ, 0, sin φ), body y = Rz(ψ)(−sin φ, 0, cos φ). ψ = 0.1·i, i = 0..20;
    # φ = 0 for i ≤ 5, 60° after. At sample 2 (φ = 0): |vi.x| = 0, |vj.x| = 1, |vk.x| = 0: tie → vi.
    # vi never tips: 18 increments of −0.1 → −1.8. (vk would stop at sample 6: −0.4; vj at once: 0.)
    # Rx(90°) with two bit-identical components, so that vi.x = vk.x = 0 exactly (a true tie).
    qx90 = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0])
    q = np.stack([qmul(qmul(qz(0.1 * i), qx90), qz(0.0 if i <= 5 else math.radians(60))) for i in range(21)])
    vecs = tasks.rotation_axis_vectors(q)
    assert vecs[0, 2, 0] == 0.0 and vecs[2, 2, 0] == 0.0 and abs(vecs[1, 2, 0]) == pytest.approx(1.0)
    assert rot(q) == pytest.approx(-1.8, abs=1e-12)
    assert rot(q, "counterclockwise") == pytest.approx(1.8, abs=1e-12)


def test_axis_choice_most_horizontal_and_at_third_sample():
    # Rolled 20° about body x for i ≤ 5, 60° after: at sample 2, |vi.x| = cos 20° ≈ 0.94,
    # |vj.x| = sin 20° ≈ 0.34, |vk.x| = 0 → vk (body x), which stays horizontal: 18 × (−0.1) = −1.8.
    # (vj would tip at sample 6: 4 × (−0.1) = −0.4.)
    q = np.stack([qmul(qz(0.1 * i), qx(math.radians(20 if i <= 5 else 60))) for i in range(21)])
    assert rot(q) == pytest.approx(-1.8, abs=1e-12)
    # Lying on its side (body z horizontal) only in the two dropped samples, upright from sample 2:
    # the axis is chosen at sample 2 → vj; full 18 increments → −1.8 (choosing vi at sample 0 would
    # give 0, since body z is vertical from sample 2 on).
    q = np.stack([qmul(qz(0.1 * i), qx(math.pi / 2)) if i < 2 else qz(0.1 * i) for i in range(21)])
    assert rot(q) == pytest.approx(-1.8, abs=1e-12)


def test_rotation_rejects_short_or_bad_input():
    with pytest.raises(ValueError):
        tasks.rotation_fitness(np.tile([1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(ConfigError, match="sideways"):
        tasks.rotation_fitness(np.tile([1.0, 0, 0, 0], (5, 1)), sign="sideways")
    # three samples: one remaining sample, no pairs → 0
    assert rot(np.tile([1.0, 0, 0, 0], (3, 1))) == 0.0


# --- dispatch -------------------------------------------------------------------------------------
def test_fitness_dispatch_by_profile():
    pts = [[0, 0], [1.09, -1.09]]
    q = yaw_series(0.1 * np.arange(51))
    ref, clean = semantics("reference"), semantics("clean")
    assert float(tasks.fitness("navigation", np.asarray(pts, float), None, ref)) == pytest.approx(
        2 * R2 - math.sqrt(2.0162) - 0.109 * R2, abs=1e-12
    )
    assert float(tasks.fitness("navigation", np.asarray(pts, float), None, clean)) == pytest.approx(
        0.801 * R2, abs=1e-12
    )
    assert float(tasks.fitness("rotation", None, q, ref)) == pytest.approx(-4.8, abs=1e-12)
    assert float(tasks.fitness("rotation", None, q, clean)) == pytest.approx(4.8, abs=1e-12)
    with pytest.raises(ConfigError, match="swimming"):
        tasks.fitness("swimming", None, q, ref)


# --- numpy vs jitted jax.numpy ----------------------------------------------------------------
def random_paths(rng, n):
    """Noisy walks along P0 → P1 → P2 at random speed, so 0, 1 and 2 targets all occur."""
    out = []
    wps = np.array([[0, 0], [1, -1], [0, -2]], dtype=float)
    for _ in range(n):
        s = np.clip(np.linspace(0, rng.uniform(0.3, 2.5), 301), 0, 2)  # progress along the legs
        leg = np.minimum(s.astype(int), 1)
        base = wps[leg] + (s - leg)[:, None] * (wps[leg + 1] - wps[leg])
        noise = np.cumsum(rng.normal(scale=0.01, size=(301, 2)), axis=0) * rng.uniform(0, 1)
        noise[0] = 0
        z = np.full((301, 1), 0.03)
        out.append(np.concatenate([base + noise, z], axis=1))
    return np.stack(out).astype(np.float32)


@pytest.mark.parametrize("rule", RULES)
def test_navigation_numpy_matches_jit(rule):
    rng = np.random.default_rng(1)
    paths = random_paths(rng, 24)
    f_np = [float(tasks.navigation_fitness(p.astype(np.float64), reached_rule=rule)) for p in paths]
    k_np = [int(tasks.navigation_reached_count(p.astype(np.float64), reached_rule=rule)) for p in paths]
    f_jax = jax.jit(jax.vmap(functools.partial(tasks.navigation_fitness, reached_rule=rule, xp=jnp)))
    k_jax = jax.jit(jax.vmap(functools.partial(tasks.navigation_reached_count, reached_rule=rule, xp=jnp)))
    np.testing.assert_allclose(np.asarray(f_jax(jnp.asarray(paths))), f_np, rtol=1e-5, atol=1e-5)
    assert np.asarray(k_jax(jnp.asarray(paths))).tolist() == k_np
    assert set(k_np) == {0, 1, 2}
    # unbatched jit too
    single = jax.jit(functools.partial(tasks.navigation_fitness, reached_rule=rule, xp=jnp))
    assert float(single(jnp.asarray(paths[0]))) == pytest.approx(f_np[0], rel=1e-5, abs=1e-5)


def random_orientations(rng, n, s=151):
    out = []
    for _ in range(n):
        q = qaxis(rng.normal(size=3), rng.uniform(0, 0.3))  # mostly upright start
        tumble = rng.uniform(0.0, 0.25)
        seq = [q]
        for _ in range(s - 1):
            d = qaxis([*rng.normal(size=2) * tumble, 1.0], rng.normal(scale=0.3))
            q = qmul(q, d)
            seq.append(q)
        out.append(np.stack(seq))
    return np.stack(out)


@pytest.mark.parametrize("sign", ("clockwise", "counterclockwise"))
def test_rotation_numpy_matches_jit(sign):
    rng = np.random.default_rng(2)
    qs = random_orientations(rng, 16).astype(np.float32)
    f_np = np.array([float(tasks.rotation_fitness(q.astype(np.float64), sign=sign)) for q in qs])
    f_jax = jax.jit(jax.vmap(functools.partial(tasks.rotation_fitness, sign=sign, xp=jnp)))
    np.testing.assert_allclose(np.asarray(f_jax(jnp.asarray(qs))), f_np, rtol=1e-5, atol=1e-5)
    assert np.ptp(f_np) > 0.5  # the cases are not all alike


def test_steering_numpy_matches_jit():
    rng = np.random.default_rng(3)
    n = 200
    joints = rng.uniform(-1, 1, size=(n, 8)).astype(np.float32)
    idx = rng.integers(0, 3, size=n).astype(np.int32)
    core = rng.uniform(-1.5, 2.0, size=(n, 2)).astype(np.float32) * np.array([1, -1], np.float32)
    anchors = rng.normal(size=(n, 8)).astype(np.float32)
    anchors[:, 0] = 0.0

    def tick(j, i, c, ax, rule, xp):
        left, right = tasks.classify_sides(ax, xp=xp)
        i = tasks.advance_target(i, c, rule, xp=xp)
        return i, tasks.steer(j, i, c, left, right, xp=xp)

    for rule in RULES:
        jit_tick = jax.jit(jax.vmap(functools.partial(tick, rule=rule, xp=jnp)))
        i_j, s_j = jit_tick(joints, idx, core, anchors)
        for r in range(n):
            i_n, s_n = tick(joints[r].astype(np.float64), idx[r], core[r].astype(np.float64), anchors[r], rule, np)
            assert int(i_j[r]) == int(i_n)
            np.testing.assert_allclose(np.asarray(s_j[r]), s_n, rtol=1e-5, atol=1e-5)


def test_fitness_dispatch_jits():
    pts = jnp.asarray([[0, 0], [1.09, -1.09]], dtype=jnp.float32)
    f = jax.jit(functools.partial(tasks.fitness, "navigation", semantics=semantics("clean"), xp=jnp))
    assert float(f(pts, None)) == pytest.approx(0.801 * R2, abs=1e-5)
    with pytest.raises(ValueError):
        tasks.navigation_fitness(np.zeros((5, 4)))
