"""The two tasks (SPEC §7): point navigation with its steering controller, and panoramic rotation.

Everything here is a pure function of sampled trajectories (the 5 Hz samples of SPEC §1.7), written
once against an array namespace `xp`: numpy for the CPU runner and for analysis, `jax.numpy` inside
jitted / vmapped code. No Python control flow depends on array values and all shapes are fixed, so e.g.
`jax.jit(functools.partial(navigation_fitness, reached_rule="distance", xp=jnp))` works. String
options (`reached_rule`, `sign`) are static: bind them before jitting.

Batches: every function takes one robot's trajectory; use `jax.vmap` for populations.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from mjxevo.config import ConfigError, Semantics, check_task

# numpy or jax arrays; kept loose because the same code returns either.
Array = Any

NAVIGATION_TARGETS: tuple[tuple[float, float], ...] = ((1.0, -1.0), (0.0, -2.0))  # P1, P2 (SPEC §7.1)
NAVIGATION_START: tuple[float, float] = (0.0, 0.0)  # P0 is taken as exactly the origin
TARGET_RANGE = 0.1  # m: half-side of the square / radius of the disc
PATH_WEIGHT = 0.1  # ω, the path-length penalty
STEERING_EXPONENT = 7  # n of g = ((π − |θ|)/π)^n
# The steering controller's target counter tests the target's square in both profiles (SPEC §7.1
# step 1; §0 lists the steering rule among what the profiles share); row 8's rule is the fitness's.
STEERING_REACHED = "square"
# The code compares against math.sin(math.pi / 4), which is 1 ulp below sqrt(2)/2; keep it exactly.
TIP_LIMIT = math.sin(math.pi / 4)
ROTATION_DROPPED_SAMPLES = 2  # t = 0 and t ≈ 0.2 s are ignored by the rotation fitness

ReachedRule = Literal["square", "distance"]
RotationSign = Literal["clockwise", "counterclockwise"]
_REACHED_RULES = ("square", "distance")
_ROTATION_SIGNS = ("clockwise", "counterclockwise")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"unknown {name} {value!r}; expected one of {', '.join(choices)}")


def _waypoints(xp: ModuleType) -> Array:
    """(N + 1, 2): P0, P1, ..., PN."""
    return xp.asarray((NAVIGATION_START, *NAVIGATION_TARGETS))


def _norm2(v: Array, xp: ModuleType) -> Array:
    """Euclidean norm over the last axis of (..., 2), as the code's sqrt(dx² + dy²)."""
    return xp.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def _positions_xy(positions: ArrayLike, xp: ModuleType) -> Array:
    xy = xp.asarray(positions)
    if xy.ndim != 2 or xy.shape[-1] not in (2, 3) or xy.shape[0] < 1:
        raise ValueError(f"navigation: expected positions of shape (S, 2) or (S, 3), got {xy.shape}")
    return xy[:, :2]


# --- point navigation: "reached" -----------------------------------------------------------------
def target_reached(xy: ArrayLike, target: ArrayLike, rule: ReachedRule = "square", xp: ModuleType = np) -> Array:
    """Whether positions are inside a target's region (SPEC §0 row 8), element-wise over (..., 2).

    "square" is the code's |dx| < 0.1 and |dy| < 0.1; "distance" is the paper's disc, with radius 0.1
    because the paper's 0.01 m is practically unreachable on 5 Hz samples. Only x, y are used, so
    (..., 3) positions are accepted too.
    """
    _check_choice("target-reached rule", rule, _REACHED_RULES)
    d = xp.asarray(xy)[..., :2] - xp.asarray(target)[..., :2]
    if rule == "square":
        return (xp.abs(d[..., 0]) < TARGET_RANGE) & (xp.abs(d[..., 1]) < TARGET_RANGE)
    return _norm2(d, xp) < TARGET_RANGE


def navigation_reached(
    positions: ArrayLike, *, reached_rule: ReachedRule = "square", xp: ModuleType = np
) -> tuple[Array, Array]:
    """(k, sample index at which target k was reached; 0 when k = 0), following SPEC §7.1.

    The code walks the samples once and tests each against the *current* target only, so target 2
    counts only at a sample strictly after the one that reached target 1 (at most one per sample).
    Vectorised as: first sample in target 1, then the first later sample in target 2.
    """
    xy = _positions_xy(positions, xp)
    n = xy.shape[0]
    wp = _waypoints(xp)
    if wp.shape[0] != 3:  # the vectorised two-stage search below is written for N = 2
        raise NotImplementedError("navigation_reached supports exactly two targets")
    in1 = target_reached(xy, wp[1], reached_rule, xp)
    in2 = target_reached(xy, wp[2], reached_rule, xp)
    idx1 = xp.argmax(in1)  # first True (0 when none; gated by found1)
    found1 = xp.any(in1)
    later2 = in2 & (xp.arange(n) > idx1)
    idx2 = xp.argmax(later2)
    found2 = found1 & xp.any(later2)
    k = found1.astype(idx1.dtype) + found2.astype(idx1.dtype)
    idx = xp.where(found2, idx2, xp.where(found1, idx1, 0))
    return k, idx


def navigation_reached_count(
    positions: ArrayLike, *, reached_rule: ReachedRule = "square", xp: ModuleType = np
) -> Array:
    """Number of targets reached in order (0, 1 or 2) by the sampled core positions."""
    return navigation_reached(positions, reached_rule=reached_rule, xp=xp)[0]


def navigation_fitness(
    positions: ArrayLike, *, reached_rule: ReachedRule = "square", xp: ModuleType = np
) -> Array:
    """Point-navigation fitness of SPEC §7.1 from the 5 Hz core samples (S, 2|3), t = 0 and final included.

    k = N:  F = Σ d_i − ω·L_N            (the path after the last target is not penalised)
    k < N:  F = Σ_{i≤k} d_i + (|P_{k+1} − P_k| − |P_{k+1} − P_T|) − ω·L
    with L the whole sampled path, L_k the path up to the sample that reached target k, P_T the last
    sample and P_0 = (0, 0). The progress term uses the next unreached target P_{k+1}, as the code does.
    """
    xy = _positions_xy(positions, xp)
    wp = _waypoints(xp)
    n_targets = wp.shape[0] - 1
    k, idx = navigation_reached(xy, reached_rule=reached_rule, xp=xp)

    step = _norm2(xy[1:] - xy[:-1], xp)
    # cum[j] = path length from sample 0 to sample j.
    cum = xp.concatenate([xp.zeros((1,), dtype=step.dtype), xp.cumsum(step)])
    total = cum[-1]
    d = _norm2(wp[1:] - wp[:-1], xp)
    d_cum = xp.concatenate([xp.zeros((1,), dtype=d.dtype), xp.cumsum(d)])  # Σ_{i≤k} d_i, k = 0..N

    complete = d_cum[-1] - PATH_WEIGHT * cum[idx]
    kk = xp.minimum(k, n_targets - 1)  # keeps the (discarded) partial branch in range when k = N
    nxt, prev = wp[kk + 1], wp[kk]
    partial = d_cum[kk] + (_norm2(nxt - prev, xp) - _norm2(nxt - xy[-1], xp)) - PATH_WEIGHT * total
    return xp.where(k == n_targets, complete, partial)


# --- point navigation: steering controller (one call per 5 Hz control tick) ----------------------
def classify_sides(anchor_x: ArrayLike, xp: ModuleType = np) -> tuple[Array, Array]:
    """(is_left, is_right) per hinge from its world anchor x, in DoF order (SPEC §7.1).

    Made once at the first control call. "Left" = x > 0 is the robot's left when it heads towards −y,
    i.e. towards the targets; an anchor at exactly x = 0 is neither and is never scaled.
    """
    x = xp.asarray(anchor_x)
    return x > 0, x < 0


def advance_target(
    target_index: ArrayLike, last_sample_xy: ArrayLike, reached_rule: ReachedRule = "square", xp: ModuleType = np
) -> Array:
    """Steering bookkeeping (step 1): advance if the previous 5 Hz sample is inside the current target.

    At most one target per call, only the current target is tested, and the index stays at N once all
    are reached. This counter is the controller's own and lags the fitness computation by one sample.
    """
    i = xp.asarray(target_index)
    wp = _waypoints(xp)
    n_targets = wp.shape[0] - 1
    current = wp[1 + xp.minimum(i, n_targets - 1)]
    inside = target_reached(last_sample_xy, current, reached_rule, xp) & (i < n_targets)
    return xp.where(inside, i + 1, i)


def wrap_angle(theta: ArrayLike, xp: ModuleType = np) -> Array:
    """Wrap to [−π, π) as ((θ + π) mod 2π) − π; floor-mod keeps the result non-negative before −π."""
    return xp.mod(xp.asarray(theta) + xp.pi, 2 * xp.pi) - xp.pi


def steering_angle(target_index: ArrayLike, core_xy: ArrayLike, xp: ModuleType = np) -> Array:
    """θ = atan2(a) − atan2(b), wrapped; a = core − previous waypoint, b = next target − previous waypoint.

    θ is the bearing of the robot's *position* relative to the current leg of the path (not its
    heading). atan2(v) is atan2(v_y, v_x), so atan2(0, 0) = 0 at the start. Meaningless once all
    targets are reached (index clamped to the last leg; `steer` then ignores it).
    """
    i = xp.asarray(target_index)
    wp = _waypoints(xp)
    leg = xp.minimum(i, wp.shape[0] - 2)
    prev, nxt = wp[leg], wp[leg + 1]
    a = xp.asarray(core_xy)[..., :2] - prev
    b = nxt - prev
    return wrap_angle(xp.arctan2(a[..., 1], a[..., 0]) - xp.arctan2(b[..., 1], b[..., 0]), xp)


def steering_gain(theta: ArrayLike, xp: ModuleType = np) -> Array:
    """g = ((π − |θ|)/π)^7: 1 on the path's line, 0 when the robot is directly behind the leg."""
    return ((xp.pi - xp.abs(xp.asarray(theta))) / xp.pi) ** STEERING_EXPONENT


def steer(
    targets: ArrayLike,
    target_index: ArrayLike,
    core_xy: ArrayLike,
    is_left: ArrayLike,
    is_right: ArrayLike,
    xp: ModuleType = np,
) -> Array:
    """Scale the joint position targets (SPEC §7.1 step 2); called after the CPG step and `advance_target`.

    θ < 0 scales the "left" joints by g, θ ≥ 0 the "right" joints; with both targets reached
    (target_index == N) the targets are returned unchanged. `core_xy` is the most recent 5 Hz sample,
    i.e. the previous tick's, because control runs before sampling.
    """
    t = xp.asarray(targets)
    i = xp.asarray(target_index)
    n_targets = len(NAVIGATION_TARGETS)
    theta = steering_angle(i, core_xy, xp)
    g = steering_gain(theta, xp)
    side = xp.where(theta < 0, xp.asarray(is_left), xp.asarray(is_right))
    scaled = xp.where(side & (i < n_targets), t * g, t)
    return scaled.astype(t.dtype)


# --- panoramic rotation ---------------------------------------------------------------------------
def rotation_axis_vectors(quaternions: ArrayLike, xp: ModuleType = np) -> Array:
    """(3, S, 3): the code's vectors [vi, vj, vk] per sample, from MuJoCo (w, x, y, z) quaternions.

    The code reads MuJoCo's (w, x, y, z) as pyrr's (x, y, z, w) without reordering; in terms of the
    true body-to-world matrix R (SPEC §7.2) the vectors it rotates come out as
      vi = (R22, −R12, R02)  (body z),  vj = (R21, −R11, R01)  (body y),  vk = (−R20, R10, −R00)  (body x).
    Component 0 is ± the body axis's world-vertical part; components 1, 2 are ± its world (y, x).
    The quaternion is normalised first, so the tipping test sees unit vectors.
    """
    q = xp.asarray(quaternions)
    q = q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    # Homogeneous diagonal (w² ± ...), equal to 1 − 2(...) for unit q but exactly 0 for an exactly
    # horizontal axis such as (√½, √½, 0, 0), so exact ties in the axis choice stay ties.
    r00 = ww + xx - yy - zz
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = ww - xx + yy - zz
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = ww - xx - yy + zz
    vi = xp.stack([r22, -r12, r02], axis=-1)
    vj = xp.stack([r21, -r11, r01], axis=-1)
    vk = xp.stack([-r20, r10, -r00], axis=-1)
    return xp.stack([vi, vj, vk], axis=0)


def rotation_fitness(quaternions: ArrayLike, *, sign: RotationSign = "clockwise", xp: ModuleType = np) -> Array:
    """Panoramic-rotation fitness of SPEC §7.2 from the 5 Hz orientations (S, 4), (w, x, y, z), S ≥ 3.

    Drops the first two samples, picks the axis (vi, vj, vk) most horizontal at the first remaining
    sample (ties to the earlier one, as the code's stable argsort), then sums the code's increment
    atan2(u.z·v.y − u.y·v.z, u.z·v.z + u.y·v.y) over consecutive pairs until the first pair whose
    first vector is tipped (|u.x| > sin(π/4)); later pairs never count, even if the robot rights
    itself. That sum is clockwise yaw seen from above; "counterclockwise" (the paper) negates it.
    """
    _check_choice("rotation sign", sign, _ROTATION_SIGNS)
    q = xp.asarray(quaternions)
    if q.ndim != 2 or q.shape[-1] != 4 or q.shape[0] <= ROTATION_DROPPED_SAMPLES:
        raise ValueError(f"rotation_fitness: expected quaternions of shape (S >= 3, 4), got {q.shape}")
    vecs = rotation_axis_vectors(q[ROTATION_DROPPED_SAMPLES:], xp)  # (3, M, 3)
    axis = xp.argmin(xp.abs(vecs[:, 0, 0]))  # argmin returns the first minimum: vi, then vj, then vk
    v = vecs[axis]  # (M, 3)
    u, w = v[:-1], v[1:]
    inc = xp.arctan2(u[:, 2] * w[:, 1] - u[:, 1] * w[:, 2], u[:, 2] * w[:, 2] + u[:, 1] * w[:, 1])
    tipped = xp.abs(u[:, 0]) > TIP_LIMIT
    upright_so_far = xp.cumsum(tipped) == 0  # the code returns at the first tipped u
    total = xp.sum(xp.where(upright_so_far, inc, xp.zeros_like(inc)))
    return total if sign == "clockwise" else -total


# --- dispatch -------------------------------------------------------------------------------------
def fitness(
    task: str,
    trajectory_positions: ArrayLike | None,
    trajectory_quaternions: ArrayLike | None,
    semantics: Semantics,
    xp: ModuleType = np,
) -> Array:
    """The fitness of one sampled episode for `task`, with the profile's rules (SPEC §0 rows 8 and 9).

    Positions (S, 2|3) are used by "navigation", quaternions (S, 4) by "rotation"; the other may be None.
    """
    check_task(task)
    if task == "navigation":
        if trajectory_positions is None:
            raise ValueError("navigation fitness needs trajectory positions")
        return navigation_fitness(trajectory_positions, reached_rule=semantics.target_reached, xp=xp)
    if trajectory_quaternions is None:
        raise ValueError("rotation fitness needs trajectory quaternions")
    return rotation_fitness(trajectory_quaternions, sign=semantics.rotation_sign, xp=xp)
