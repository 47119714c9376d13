"""The jitted episode: `lax.scan`s over 5 Hz ticks, each a loop of MJX physics steps (SPEC §1.7).

Per tick: physics steps up to the tick, then control (CPG map, targets, steering for navigation),
then the sample. The tick pattern comes from `timing.episode_schedule`, the same float64 schedule the
CPU runner follows, so both engines step, control and sample at identical step indices.
"""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjxevo import tasks
from mjxevo.brain.cpg import cpg_output
from mjxevo.config import Semantics, check_task
from mjxevo.sim import warp_steps
from mjxevo.sim.timing import Schedule


@dataclasses.dataclass(frozen=True)
class EpisodeBatch:
    """Per-episode inputs of one template group (leading axis E = episodes).

    Attributes:
      fields: robot model fields (templates.ROBOT_FIELDS), each (E, ...) shaped like the template's.
      cpg_matrix: (E, 2H, 2H) discrete CPG map in DoF order, zero-padded past the robot's hinges.
      cpg_state: (E, 2H) initial CPG state, zero past the robot's hinges.
      dof_actuator: (E, H) template position-actuator id of each DoF, nu (out of range) when unused.
      dof_joint: (E, H) template joint id of each DoF (0 when unused; masked).
      dof_mask: (E, H) which DoFs exist.
    """

    fields: dict[str, jax.Array]
    cpg_matrix: jax.Array
    cpg_state: jax.Array
    dof_actuator: jax.Array
    dof_joint: jax.Array
    dof_mask: jax.Array


jax.tree_util.register_dataclass(
    EpisodeBatch, data_fields=["fields", "cpg_matrix", "cpg_state", "dof_actuator", "dof_joint", "dof_mask"], meta_fields=[]
)


# The CPG map in float64's range (SPEC §3.6). An RK4 map with |ω| > 14.1 rad/s grows every tick: in
# the CPU runner's float64 its state lasts ~1,000 binary orders and the outputs saturate, while a float32
# state overflows after ~128, and 0·inf then turns the targets to NaN. So the rollout holds each state
# entry as float32 mantissa × 2**int32 exponent, which the map scales exactly (by powers of two), and
# overflows to ±inf where float64 would.
F64_MAX_EXP = 1024  # float64 overflows at 2**1024
BAD_CTRL = mujoco.mjMAXVAL  # C MuJoCo's bound on a control (mju_isBad: 1e10)
BAD_STATE = mujoco.mjMAXVAL  # and on qpos, qvel, qacc: past it C MuJoCo warns and resets (sim.cpu); here -inf
# A term from a state entry more than 2**120 below the row's largest is dropped: below float32
# rounding unless the matrix entries differ by more than 2**96, and ldexp would make it subnormal,
# which GPUs flush to zero.
_CPG_MIN_SHIFT = -120


def cpg_split(state: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A CPG state as (mantissa in [0.5, 1) or 0, exponent), elementwise."""
    return jnp.frexp(state)


def cpg_advance(matrix: jax.Array, mant: jax.Array, expo: jax.Array, live: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One tick of s <- matrix @ s on a split state, with float64's overflow (inf, then 0·inf = NaN).

    `live` masks the state entries that exist: padding stays 0, as if absent, once a real entry is
    inf or NaN."""
    used = (matrix != 0) & (mant != 0)[None, :]
    top = jnp.max(jnp.where(used, expo[None, :], jnp.iinfo(expo.dtype).min), axis=1)
    top = jnp.where(jnp.any(used, axis=1), top, 0)  # a row of zeros stays 0
    shift = expo[None, :] - top[:, None]
    prod = matrix * mant[None, :]  # each product's own range, as float64 would overflow it
    _, pe = jnp.frexp(prod)
    finite = jnp.isfinite(prod)
    prod = jnp.where(finite & (pe + expo[None, :] > F64_MAX_EXP), jnp.copysign(jnp.inf, prod), prod)
    terms = jnp.where(finite & (shift < _CPG_MIN_SHIFT), 0.0, jnp.ldexp(prod, jnp.clip(shift, _CPG_MIN_SHIFT, 0)))
    row = terms[:, 0]
    for j in range(1, terms.shape[1]):  # in column order: a reduce's order varied between programs
        row = row + terms[:, j]
    mant, k = jnp.frexp(row)
    expo = top + k
    mant = jnp.where(jnp.isfinite(mant) & (expo > F64_MAX_EXP), jnp.copysign(jnp.inf, mant), mant)
    expo = jnp.where(jnp.isfinite(mant), expo, 0)  # inf and NaN carry no exponent
    return jnp.where(live, mant, 0), jnp.where(live, expo, 0)


def cpg_value(mant: jax.Array, expo: jax.Array) -> jax.Array:
    """The state entries in the working float type: past its range, ±inf (outputs saturate) or 0."""
    return jnp.ldexp(mant, expo)


def state_is_bad(d: mjx.Data) -> jax.Array:
    """C MuJoCo's divergence test (mj_checkPos, mj_checkVel, mj_checkAcc): any NaN or |x| > 1e10.

    A float32 state can blow up and stay finite, which the fitness would score as a real episode."""
    return jnp.any(jnp.stack([jnp.any(~(jnp.abs(x) <= BAD_STATE)) for x in (d.qpos, d.qvel, d.qacc)]))


def segments(schedule: Schedule) -> np.ndarray:
    """Physics steps before each tick (control + sample) and, last, before the final sample."""
    s = schedule.sample_steps
    if not np.array_equal(schedule.control_steps, s[1:-1]):
        raise ValueError("the rollout assumes every in-loop sample coincides with a control call")
    return np.diff(s).astype(np.int32)


# A timestep that does not divide the 0.2-s tick (3 ms: 66-67 steps) makes runs of one or two ticks
# (199 in a 60-s episode); past this many runs the one-scan plan keeps the program small.
MAX_TICK_RUNS = 32


def tick_runs(seg: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, stop, steps) of each maximal run of consecutive ticks with equal step counts, for the
    ticks of `segments` (all but its last entry)."""
    ticks = np.asarray(seg[:-1])
    edges = [0, *(np.flatnonzero(np.diff(ticks)) + 1).tolist(), len(ticks)]
    return [(a, b, int(ticks[a])) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def scan_plan(seg: np.ndarray, by_tick_runs: bool) -> list[tuple[int, int, int, int]]:
    """The tick scans of an episode, (start, stop, lo, hi) each: ticks start..stop-1 step lo to hi
    times (`advance`). One scan over every tick at the shortest and longest tick's counts, or with
    `by_tick_runs` one per run of equal ticks (`tick_runs`, at most MAX_TICK_RUNS), lo = hi."""
    ticks = np.asarray(seg[:-1])
    runs = tick_runs(seg)
    if by_tick_runs and 0 < len(runs) <= MAX_TICK_RUNS:
        return [(a, b, n, n) for a, b, n in runs]
    return [(0, len(ticks), int(ticks.min()), int(ticks.max())) if len(ticks) else (0, 0, 0, 0)]


def advance(step, state, n, lo: int, hi: int, step_many=None, per_call: int = 1):
    """Apply `step` n times, lo <= n <= hi, with known trip counts only.

    A loop with a traced bound becomes a while loop that, on a GPU, copies its predicate to the host
    every step. Ticks differ by a step or two (float64 schedule), so where lo < hi the last `hi - lo`
    steps are always computed and kept only where the tick has them (`scan_plan`). `step_many(k)`,
    when given, is `step` k times in one call (`warp_steps.steps`): the first `lo` steps go in calls
    of `per_call` (the rest in one).
    """
    if step_many is None or per_call <= 1:
        state = jax.lax.fori_loop(0, lo, lambda _, x: step(x), state)
    elif lo > 0:
        k = min(per_call, lo)
        calls, rest = divmod(lo, k)
        state = step_many(k)(state) if calls == 1 else jax.lax.fori_loop(0, calls, lambda _, x: step_many(k)(x), state)
        if rest:
            state = step_many(rest)(state)
    if hi == lo:
        return state

    def extra(j, x):
        keep = j < n - lo
        return jax.tree.map(lambda new, old: jnp.where(keep, new, old), step(x), x)

    return jax.lax.fori_loop(0, hi - lo, extra, state)


# MuJoCo Warp overflow bits (mujoco_warp OverflowType) that mean contacts or constraint rows were dropped.
# ITERATIONS / LS_ITERATIONS (solver hit its iteration cap) are expected at 4 Newton iterations.
WARP_DROPPED = 1 | 2 | 4 | 8 | 16  # NEFC, NJMAX_NNZ, BROADPHASE, NARROWPHASE, CCD


def warp_njmax(model: mujoco.MjModel, contacts: int) -> int:
    """Constraint rows an episode's MuJoCo Warp data has room for: `contacts` contacts (pyramidal cone,
    condim 3: 4 rows a contact) plus two limit rows per joint."""
    return 4 * contacts + 2 * model.njnt


def warp_data(model: mujoco.MjModel, episodes: int, contacts: int) -> mjx.Data:
    """Initial MuJoCo Warp data for a batch: a contact pool of `contacts` per episode (shared by the
    batch) and room for as many in each episode's constraint rows (`warp_njmax`)."""
    return mjx.make_data(model, impl="warp", naconmax=episodes * contacts, njmax=warp_njmax(model, contacts))


def placed(template: mjx.Model, data0: mjx.Data, fields: dict[str, jax.Array]) -> tuple[mjx.Model, mjx.Data]:
    """The template model and initial data of one robot: its placement's fields (one episode's, unbatched)
    written into the template, the state at the robot's qpos0."""
    warp = template.impl == mjx.Impl.WARP
    # Warp's model has no dof_M0 and stores geom_aabb as (ngeom, 2, 3).
    m = template.tree_replace({k: v.reshape(getattr(template, k).shape) for k, v in fields.items() if not (warp and k == "dof_M0")})
    return m, data0.replace(qpos=fields["qpos0"])


def make_rollout(
    template: mjx.Model,
    schedule: Schedule,
    task: str,
    semantics: Semantics,
    num_hinges: int,
    sequential: bool = False,
    steps_per_call: int = 1,
    by_tick_runs: bool = False,
):
    """A function (EpisodeBatch, data0) -> (fitness (E,), samples (E, S, 7), dropped (E,)), to be
    jitted. `data0` is the initial (unbatched) mjx.Data: `mjx.make_data(template)` when None, which
    only the JAX implementation allows; MuJoCo Warp's data holds a contact pool sized for the whole
    batch (`warp_data`), too large to embed in the program. `sequential` maps over episodes one at a
    time (`lax.map`) instead of vmapping them: see `Engine` for why on CPU. `dropped` flags episodes
    whose physics dropped contacts or constraint rows (MuJoCo Warp's overflow bits; always False on
    JAX); their fitness is -inf, like a non-finite episode's. `steps_per_call` > 1 (MuJoCo Warp only)
    runs up to that many of a tick's physics steps in one FFI call (`warp_steps`); results are the
    same, the host does one callback per call instead of one per step. `by_tick_runs` scans each run of
    ticks with equal step counts on its own (`scan_plan`; 5 runs in a 30-s episode at 4 ms), so every
    tick steps exactly its count; otherwise, and past MAX_TICK_RUNS runs, one scan computes the longest
    tick's count every tick and discards the extra steps (a select over all of Data each). The same
    steps either way: meant for MuJoCo Warp, whose step is one small FFI call to trace; MJX-JAX would
    trace its whole step once per run."""
    check_task(task)
    seg_np = segments(schedule)
    seg = jnp.asarray(seg_np)
    plan = scan_plan(seg_np, by_tick_runs)
    navigation = task == "navigation"
    output = semantics.cpg_output
    H = num_hinges
    warp = template.impl == mjx.Impl.WARP

    def episode(data0, fields: dict[str, jax.Array], cpg_matrix, cpg_state, dof_actuator, dof_joint, dof_mask):
        m, d = placed(template, data0, fields)

        def step(d):
            return mjx.step(m, d)

        def many(k):
            return lambda d: warp_steps.steps(k)(m, d)

        go = functools.partial(advance, step, step_many=many if warp else None, per_call=steps_per_call)

        def tick(carry, inp, lo: int, hi: int):
            d, (mant, expo), last_xy, target, is_left, is_right, bad = carry
            n, first = inp
            d = go(d, n, lo, hi)
            bad = bad | state_is_bad(d)  # checked at ticks, where the CPU runner reads MuJoCo's warnings
            mant, expo = cpg_advance(cpg_matrix, mant, expo, live)
            x = cpg_value(mant[:H], expo[:H])
            targets = jnp.where(dof_mask, cpg_output(x, output, xp=jnp), 0.0)
            if navigation:
                new_left, new_right = tasks.classify_sides(d.xanchor[dof_joint, 0], xp=jnp)
                is_left = jnp.where(first, new_left & dof_mask, is_left)
                is_right = jnp.where(first, new_right & dof_mask, is_right)
                target = tasks.advance_target(target, last_xy, tasks.STEERING_REACHED, xp=jnp)  # both profiles
                targets = tasks.steer(targets, target, last_xy, is_left, is_right, xp=jnp)
            ctrl = jnp.zeros(template.nu, d.ctrl.dtype).at[dof_actuator].set(targets, mode="drop")
            # C MuJoCo's rule (mj_fwdActuation): any NaN or |ctrl| > 1e10 zeroes every control
            bad_ctrl = jnp.any(jnp.isnan(ctrl) | (jnp.abs(ctrl) > BAD_CTRL))
            d = d.replace(ctrl=jnp.where(bad_ctrl, 0.0, ctrl))
            sample = d.qpos[:7]
            return (d, (mant, expo), sample[:2], target, is_left, is_right, bad), sample

        no = jnp.zeros(H, bool)
        live = jnp.concatenate([dof_mask, dof_mask])
        carry = (d, cpg_split(cpg_state), d.qpos[:2], jnp.int32(0), no, no, jnp.bool_(False))
        firsts = jnp.arange(seg.shape[0] - 1) == 0
        parts = []
        for a, b, lo, hi in plan:
            carry, part = jax.lax.scan(functools.partial(tick, lo=lo, hi=hi), carry, (seg[a:b], firsts[a:b]))
            parts.append(part)
        samples = parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=0)
        last = int(seg_np[-1])
        d = go(carry[0], last, last, last)
        samples = jnp.concatenate([fields["qpos0"][None, :7], samples, d.qpos[None, :7]], axis=0)
        f = tasks.fitness(task, samples[:, :3], samples[:, 3:7], semantics, xp=jnp)
        dropped = (d._impl.overflow & WARP_DROPPED) != 0 if warp else jnp.bool_(False)
        ok = jnp.isfinite(f) & jnp.all(jnp.isfinite(samples)) & ~dropped & ~carry[-1] & ~state_is_bad(d)
        return jnp.where(ok, f, -jnp.inf), samples, dropped

    def rollout(batch: EpisodeBatch, data0: mjx.Data | None = None) -> tuple[jax.Array, jax.Array, jax.Array]:
        chex.assert_rank(batch.cpg_matrix, 3)
        chex.assert_shape(batch.cpg_state, (batch.cpg_matrix.shape[0], 2 * H))
        if data0 is None:
            if warp:
                raise ValueError("a MuJoCo Warp rollout needs its initial data (rollout.warp_data)")
            data0 = mjx.make_data(template)
        args = (batch.fields, batch.cpg_matrix, batch.cpg_state, batch.dof_actuator, batch.dof_joint, batch.dof_mask)
        if sequential:
            return jax.lax.map(lambda a: episode(data0, *a), args)
        return jax.vmap(functools.partial(episode, data0))(*args)

    return rollout
