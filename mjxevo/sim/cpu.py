"""The CPU episode runner on MuJoCo C (SPEC §1.7, §7): the reference engine and the tests' oracle.

One episode = the original loop: at t = 0 targets 0 and one sample; then, while data.time < T, per
physics step: control if a 5 Hz tick is due (CPG step, targets, steering for navigation), a sample if
due, one mj_step; a final sample after the loop. The tick times come from `timing.episode_schedule`,
which replicates the float64 time arithmetic; the runner checks data.time against it at every event.
Between events it calls mj_step(m, d, n), which is the same as n single steps.

On a bad state (NaN or |x| > 1e10 in qpos, qvel or qacc) MuJoCo resets mjData, time and controls
included. The original loop runs on data.time and its last tick times, so it carries on: the robot
restarts from the initial pose with zero controls, and the next control and sample happen when the new
clock reaches the next tick after the last ones done, i.e. at the same schedule steps on the new clock;
the CPG state and the steering state carry on. `Semantics.autoreset` (reference) replicates that; without
it (clean) the episode ends there and scores NaN.

After a reset the state is always the same (initial pose, zero controls, no warm start, clock 0), so a
second reset before the next control call would recur for ever: the original loop never ends. The
runner ends such an episode at that second reset and scores it NaN. Otherwise every reset uses up a
control call, so an episode has at most one reset more than control calls.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from mjxevo import tasks
from mjxevo.body.tree import Body
from mjxevo.brain.cpg import CpgMap, cpg_map, cpg_network
from mjxevo.config import CONTROL_PERIOD, Physics, Semantics, check_task
from mjxevo.model import mjcf
from mjxevo.sim.timing import Schedule, episode_schedule

_BAD_STATE = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """The 5 Hz samples of one episode.

    Attributes:
      times: (S,) data.time at each sample.
      positions: (S, 3) free-joint qpos[0:3], the core's centre in the world.
      quaternions: (S, 4) free-joint qpos[3:7], MuJoCo order (w, x, y, z).
      diverged: the episode ended at a bad (non-finite or huge) state; samples from then on are NaN.
      resets: MuJoCo's resets at a bad state, the episode carrying on after all but (when it ended there)
        the last (`Semantics.autoreset`).
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    diverged: bool = False
    resets: int = 0


@dataclasses.dataclass(frozen=True)
class Episode:
    """A trajectory and its fitness (NaN when the episode ended at a bad state)."""

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    fitness: float
    diverged: bool = False
    resets: int = 0


def hinge_joint_ids(model: mujoco.MjModel, num_hinges: int) -> np.ndarray:
    """MuJoCo joint ids of "hinge<k>" in DoF order (joint 0 is the free joint)."""
    return np.array([model.joint(f"hinge{k}").id for k in range(num_hinges)], dtype=np.int64)


def simulate(
    body: Body,
    params: ArrayLike,
    task: str,
    semantics: Semantics,
    physics: Physics,
    duration: float | None = None,
    *,
    model_xml: str | None = None,
) -> Trajectory:
    """Run one episode and return its samples (no fitness)."""
    check_task(task)
    if duration is None:
        duration = semantics.duration(task)
    xml = model_xml if model_xml is not None else mjcf(body, semantics, physics)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    n = body.num_hinges
    if model.nu != 2 * n:
        raise ValueError(f"model has {model.nu} actuators, body needs {2 * n}")
    schedule = episode_schedule(float(duration), float(model.opt.timestep), CONTROL_PERIOD)
    params = np.asarray(params, dtype=np.float64)
    cpg = cpg_map(cpg_network(body), params, semantics.cpg_initial_state, semantics.cpg_output)
    return _run(model, data, cpg, n, task, semantics, schedule)


def run_episode(
    body: Body,
    params: ArrayLike,
    task: str,
    semantics: Semantics,
    physics: Physics,
    duration: float | None = None,
    *,
    model_xml: str | None = None,
) -> Episode:
    """Run one episode on MuJoCo C and score it with the task's fitness (SPEC §7)."""
    traj = simulate(body, params, task, semantics, physics, duration, model_xml=model_xml)
    if traj.diverged:
        fit = float("nan")
    else:
        fit = float(tasks.fitness(task, traj.positions, traj.quaternions, semantics))
    return Episode(traj.times, traj.positions, traj.quaternions, fit, traj.diverged, traj.resets)


def _run(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cpg: CpgMap,
    num_hinges: int,
    task: str,
    semantics: Semantics,
    schedule: Schedule,
) -> Trajectory:
    steer = task == "navigation"
    joint_ids = hinge_joint_ids(model, num_hinges)
    num_samples = schedule.num_samples
    times = np.full(num_samples, np.nan)
    qpos = np.full((num_samples, 7), np.nan)

    # t = 0: targets = the initial DoF states (0), one sample.
    data.ctrl[:] = 0.0
    times[0] = data.time
    qpos[0] = data.qpos[0:7]
    state = cpg.initial_state
    target_index = 0
    sides: tuple[np.ndarray, np.ndarray] | None = None
    last_k = 0

    controls = {int(s): i for i, s in enumerate(schedule.control_steps)}
    samples = {int(s): i for i, s in enumerate(schedule.sample_steps[1:-1], start=1)}
    events = sorted(set(controls) | set(samples))
    step = 0
    diverged = False
    resets = 0
    resets_since_control = 0
    for e in events:
        step, r, diverged = _advance(model, data, step, e, resets_since_control, semantics.autoreset)
        resets += r
        resets_since_control += r
        if diverged:
            break
        if e in controls:
            resets_since_control = 0
            _check_time(data.time, schedule.control_times[controls[e]])
            state = cpg.step(state)
            targets = cpg.targets(state)
            if steer:
                if sides is None:  # made once, at the first control call (SPEC §7.1)
                    sides = tasks.classify_sides(data.xanchor[joint_ids, 0])
                last_xy = qpos[last_k, 0:2]  # the previous tick's sample: control runs first
                target_index = int(tasks.advance_target(target_index, last_xy, tasks.STEERING_REACHED))
                targets = tasks.steer(targets, target_index, last_xy, sides[0], sides[1])
            data.ctrl[0::2] = targets
            data.ctrl[1::2] = 0.0
        if e in samples:
            k = samples[e]
            _check_time(data.time, schedule.sample_times[k])
            times[k] = data.time
            qpos[k] = data.qpos[0:7]
            last_k = k
    if not diverged:
        step, r, diverged = _advance(model, data, step, schedule.num_steps, resets_since_control, semantics.autoreset)
        resets += r
    if not diverged:
        _check_time(data.time, schedule.sample_times[-1])
        times[-1] = data.time
        qpos[-1] = data.qpos[0:7]
    return Trajectory(times, qpos[:, 0:3].copy(), qpos[:, 3:7].copy(), diverged, resets)


def _advance(model: mujoco.MjModel, data: mujoco.MjData, step: int, target: int, resets_since_control: int,
             autoreset: bool) -> tuple[int, int, bool]:
    """Step from schedule step `step` to `target`; returns (step, resets seen, ended at a bad state).

    After a reset the new clock counts from 0 again (data.time = j timesteps), and the original loop
    does nothing until the clock reaches the next tick, which is `target` or later. Several resets
    within one mj_step(m, d, n) show as one (mj_resetData clears the warnings), but only where the
    episode never ends, which the next try catches."""
    resets = 0
    while step < target:
        mujoco.mj_step(model, data, target - step)
        if not _bad_state(data):
            return target, resets, False
        resets += 1
        if not autoreset or resets_since_control + resets >= 2:  # see the module docstring
            return target, resets, True
        for w in _BAD_STATE:
            data.warning[w].number = 0  # so that the next reset shows
        step = _steps_since_reset(data.time, model.opt.timestep)
    return step, resets, False


def _steps_since_reset(time: float, timestep: float) -> int:
    """The number of mj_steps that accumulate `time` from 0, as MuJoCo adds `timestep` each step."""
    t, j = 0.0, 0
    while t < time:
        t += timestep
        j += 1
    if t != time:
        raise RuntimeError(f"data.time {time!r} after a reset is not a whole number of {timestep!r} steps")
    return j


def _bad_state(data: mujoco.MjData) -> bool:
    # MuJoCo resets mjData (time included) on a bad state: see the module docstring.
    return any(data.warning[w].number > 0 for w in _BAD_STATE)


def _check_time(actual: float, expected: float) -> None:
    if actual != expected:
        raise RuntimeError(f"data.time {actual!r} disagrees with the schedule {expected!r}")
