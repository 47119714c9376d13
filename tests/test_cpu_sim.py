"""The 5 Hz schedule (SPEC §1.7) and the CPU MuJoCo episode runner."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from mjxevo import model, tasks
from mjxevo.body.modules import ModuleType as T
from mjxevo.body.tree import Body, build_body
from mjxevo.brain.cpg import cpg_network, cpg_output, weight_matrix
from mjxevo.config import Physics, semantics
from mjxevo.sim.cpu import Episode, run_episode, simulate
from mjxevo.sim.timing import episode_schedule

REFERENCE = semantics("reference")
CLEAN = semantics("clean")
CHEAP = Physics(integrator="implicitfast", timestep=0.005, iterations=10, ls_iterations=10)
REF_PHYSICS = Physics()


def golden_body() -> Body:
    return build_body(
        [(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.BRICK, 1, 0, 0), (T.HINGE, 0, 3, 1), (T.BRICK, 0, 2, 0), (T.HINGE, 4, 0, 0)]
    )


def params_for(body: Body, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=cpg_network(body).num_params)


# --- schedule --------------------------------------------------------------------------------------
@pytest.mark.parametrize("duration, controls, samples", [(30.0, 149, 151), (40.0, 199, 201), (60.0, 299, 301)])
def test_reference_counts(duration: float, controls: int, samples: int) -> None:
    s = episode_schedule(duration, 0.0005)
    assert s.num_controls == controls
    assert s.num_samples == samples
    assert s.sample_steps[0] == 0 and s.sample_times[0] == 0.0
    assert s.sample_steps[-1] == s.num_steps
    assert s.control_times[0] == pytest.approx(0.2, abs=1e-9)
    assert s.control_times[-1] == pytest.approx(duration - 0.2, abs=1e-3)
    # 400 physics steps per control tick, but float drift in data.time makes a few ticks 399 or 401
    gaps = np.diff(s.control_steps)
    assert np.all(np.abs(gaps - 400) <= 1) and np.mean(gaps == 400) > 0.9
    assert s.control_steps[-1] + 400 >= s.num_steps - 1
    # in-loop samples and controls happen at the same steps
    np.testing.assert_array_equal(s.sample_steps[1:-1], s.control_steps)


def test_reference_30s_details() -> None:
    s = episode_schedule(30.0, 0.0005)
    np.testing.assert_allclose(s.sample_times[:-1], 0.2 * np.arange(150), atol=1e-3)
    assert s.sample_times[-1] == pytest.approx(30.0005, abs=1e-9)  # float drift: one extra step
    assert s.num_steps == 60001
    assert s.control_times[-1] == pytest.approx(29.8, abs=1e-3)


@pytest.mark.parametrize("timestep", [0.001, 0.002, 0.005, 0.01])
@pytest.mark.parametrize("duration", [30.0, 40.0, 60.0])
def test_other_timesteps_sensible(timestep: float, duration: float) -> None:
    s = episode_schedule(duration, timestep)
    ticks = round(duration / 0.2)
    assert s.num_controls == ticks - 1
    assert s.num_samples == ticks + 1
    assert duration <= s.sample_times[-1] < duration + timestep + 1e-9
    period_steps = round(0.2 / timestep)
    assert np.all(np.abs(np.diff(s.control_steps) - period_steps) <= 1)


def test_schedule_time_matches_mujoco() -> None:
    """data.time accumulates exactly as the schedule does (Euler and RK4 both add timestep)."""
    for integrator in ("RK4", "implicitfast"):
        xml = model.mjcf(build_body([(T.CORE, -1, -1, 0)]), REFERENCE, Physics(integrator=integrator, timestep=0.0005))
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        s = episode_schedule(2.0, 0.0005)
        step = 0
        for k, target in zip(s.sample_steps, s.sample_times):
            mujoco.mj_step(m, d, int(k) - step)
            step = int(k)
            assert d.time == target


# --- runner ----------------------------------------------------------------------------------------
def test_short_episode_shapes_and_times() -> None:
    body = golden_body()
    ep = run_episode(body, params_for(body, 0), "rotation", REFERENCE, REF_PHYSICS, duration=2.0)
    assert isinstance(ep, Episode)
    s = episode_schedule(2.0, REF_PHYSICS.timestep)
    assert ep.positions.shape == (s.num_samples, 3) == (11, 3)
    assert ep.quaternions.shape == (11, 4)
    np.testing.assert_array_equal(ep.times, s.sample_times)  # data.time == schedule, exactly
    assert np.all(np.isfinite(ep.positions)) and np.all(np.isfinite(ep.quaternions))
    np.testing.assert_array_equal(ep.positions[0], [0, 0, 0.03015])
    np.testing.assert_array_equal(ep.quaternions[0], [0, 0, 0, 1])
    np.testing.assert_allclose(np.linalg.norm(ep.quaternions, axis=1), 1.0, atol=1e-9)
    assert np.isfinite(ep.fitness) and not ep.diverged


def _hand_rolled(body: Body, params: np.ndarray, task: str, sem, physics: Physics, duration: float):
    """The original loop written out literally, one mj_step at a time (SPEC §1.7, §7.1)."""
    m = mujoco.MjModel.from_xml_string(model.mjcf(body, sem, physics))
    d = mujoco.MjData(m)
    w = weight_matrix(cpg_network(body), params)
    n = body.num_hinges
    state = np.full(2 * n, sem.cpg_initial_state)
    d.ctrl[:] = 0.0
    samples = [d.qpos[0:7].copy()]
    last_control = last_sample = 0.0
    target_index = 0
    sides = None
    steps = 0
    while d.time < duration:
        if d.time >= last_control + 0.2:
            dt = 0.2  # revolve2 0.3's CpgActorController._rk45, literally
            a1 = np.matmul(w, state)
            a2 = np.matmul(w, (state + dt / 2 * a1))
            a3 = np.matmul(w, (state + dt / 2 * a2))
            a4 = np.matmul(w, (state + dt * a3))
            state = state + dt / 6 * (a1 + 2 * (a2 + a3) + a4)
            targets = cpg_output(state[:n], sem.cpg_output)
            if task == "navigation":
                if sides is None:
                    sides = tasks.classify_sides(d.xanchor[1 : 1 + n, 0])
                xy = samples[-1][:2]
                target_index = tasks.advance_target(target_index, xy, "square")  # SPEC §7.1 step 1, both profiles
                targets = tasks.steer(targets, target_index, xy, *sides)
            for i in range(n):
                d.ctrl[2 * i] = targets[i]
                d.ctrl[2 * i + 1] = 0.0
            last_control = math.floor(d.time / 0.2) * 0.2
        if d.time >= last_sample + 0.2:
            samples.append(d.qpos[0:7].copy())
            last_sample = int(d.time / 0.2) * 0.2
        mujoco.mj_step(m, d)  # on a bad state MuJoCo resets d, time included, and the loop carries on
        steps += 1
        assert steps < 100 * duration / m.opt.timestep, "the loop keeps resetting"
    samples.append(d.qpos[0:7].copy())
    return np.array(samples)


@pytest.mark.parametrize("task", ["rotation", "navigation"])
def test_runner_matches_hand_rolled_loop(task: str) -> None:
    body = golden_body()
    p = params_for(body, 1) * 3.0  # strong oscillation so the robot moves and steering matters
    ep = run_episode(body, p, task, REFERENCE, REF_PHYSICS, duration=2.0)
    ref = _hand_rolled(body, p, task, REFERENCE, REF_PHYSICS, 2.0)
    np.testing.assert_array_equal(ep.positions, ref[:, 0:3])
    np.testing.assert_array_equal(ep.quaternions, ref[:, 3:7])
    assert np.ptp(ep.positions[:, 0]) > 1e-4  # it did move


def test_steering_changes_the_trajectory() -> None:
    """Navigation steering must be active: the same brain without it (rotation task) moves differently."""
    body = golden_body()
    p = params_for(body, 1) * 3.0
    nav = simulate(body, p, "navigation", REFERENCE, CHEAP, duration=2.0)
    rot = simulate(body, p, "rotation", REFERENCE, CHEAP, duration=2.0)
    np.testing.assert_array_equal(nav.positions[:2], rot.positions[:2])  # identical before the first tick acts
    assert not np.array_equal(nav.positions, rot.positions)


def test_zero_hinge_robot_stands_still() -> None:
    # symmetric and flat (a brick rolled by π/2 is 2.6 mm taller than the core and tips the robot)
    body = build_body([(T.CORE, -1, -1, 0), (T.BRICK, 0, 0, 0), (T.BRICK, 0, 2, 0)])
    ep = run_episode(body, np.zeros(0), "rotation", REFERENCE, REF_PHYSICS, duration=1.0)
    np.testing.assert_allclose(ep.positions[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(ep.positions[:, 2], 0.03015, atol=2e-3)
    np.testing.assert_allclose(np.abs(ep.quaternions @ [0, 0, 0, 1]), 1.0, atol=1e-6)
    assert ep.fitness == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("sem", [REFERENCE, CLEAN], ids=["reference", "clean"])
@pytest.mark.parametrize("task", ["navigation", "rotation"])
def test_fitness_finite(task: str, sem) -> None:
    body = golden_body()
    ep = run_episode(body, params_for(body, 2), task, sem, CHEAP, duration=2.0)
    assert np.isfinite(ep.fitness)
    assert ep.fitness == pytest.approx(float(tasks.fitness(task, ep.positions, ep.quaternions, sem)))


def test_default_duration_from_semantics() -> None:
    body = build_body([(T.CORE, -1, -1, 0)])
    short = dataclasses.replace(REFERENCE, rotation_duration=1.0)
    ep = run_episode(body, np.zeros(0), "rotation", short, CHEAP)
    assert ep.positions.shape[0] == 6  # 0, 0.2, ..., 0.8, final


def test_deterministic() -> None:
    body = golden_body()
    p = params_for(body, 3)
    a = run_episode(body, p, "navigation", REFERENCE, CHEAP, duration=2.0)
    b = run_episode(body, p, "navigation", REFERENCE, CHEAP, duration=2.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.quaternions, b.quaternions)
    assert a.fitness == b.fitness


def test_model_xml_override() -> None:
    body = golden_body()
    p = params_for(body, 4)
    xml = model.mjcf(body, REFERENCE, CHEAP)
    a = run_episode(body, p, "rotation", REFERENCE, CHEAP, duration=1.0, model_xml=xml)
    b = run_episode(body, p, "rotation", REFERENCE, CHEAP, duration=1.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    with pytest.raises(ValueError):
        run_episode(build_body([(T.CORE, -1, -1, 0)]), np.zeros(0), "rotation", REFERENCE, CHEAP, 1.0, model_xml=xml)


@pytest.mark.slow
def test_reference_rotation_episode_30s() -> None:
    body = golden_body()
    ep = run_episode(body, params_for(body, 5), "rotation", REFERENCE, REF_PHYSICS)
    assert ep.positions.shape == (151, 3)
    assert ep.times[-1] == pytest.approx(30.0005)
    assert np.isfinite(ep.fitness)


# Explicit Euler at 2.5 ms holds the golden body at rest but blows up under strong oscillation; at 3 ms
# it blows up more often; at 3.5 ms it blows up at rest too, before the first control call.
EULER = Physics(integrator="Euler", timestep=0.0025)


@pytest.mark.parametrize(
    "task, timestep, params, min_resets",
    [("rotation", 0.0025, np.full(4, 10.0), 2), ("navigation", 0.0025, np.full(4, 10.0), 2),
     ("rotation", 0.003, 20 * np.random.default_rng(0).normal(size=4), 10)],
)
def test_divergence_carries_on_after_mujocos_reset_in_reference(task, timestep, params, min_resets, tmp_path,
                                                               monkeypatch) -> None:
    """On a bad state MuJoCo resets mjData, time included; the original loop runs on data.time and
    carries on. The runner follows it sample for sample: the literal loop is the oracle."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to ./MUJOCO_LOG.TXT
    body = golden_body()
    physics = Physics(integrator="Euler", timestep=timestep)
    ep = run_episode(body, params, task, REFERENCE, physics, 4.0)
    ref = _hand_rolled(body, params, task, REFERENCE, physics, 4.0)
    assert ep.resets >= min_resets and not ep.diverged
    np.testing.assert_array_equal(ep.positions, ref[:, 0:3])
    np.testing.assert_array_equal(ep.quaternions, ref[:, 3:7])
    np.testing.assert_array_equal(ep.times, episode_schedule(4.0, timestep).sample_times)  # the new clock's
    assert np.isfinite(ep.fitness)
    assert ep.fitness == float(tasks.fitness(task, ref[:, 0:3], ref[:, 3:7], REFERENCE))


def test_divergence_that_recurs_before_a_control_call_ends_the_episode(tmp_path, monkeypatch) -> None:
    """Every reset restarts from the same state with zero controls; at explicit Euler 3.5 ms the golden
    body blows up from there before the first tick, so the original loop would reset for ever. The
    runner ends the episode at the second reset and scores it NaN."""
    monkeypatch.chdir(tmp_path)
    body = golden_body()
    physics = Physics(integrator="Euler", timestep=0.0035)
    ep = run_episode(body, np.zeros(4), "rotation", REFERENCE, physics, 2.0)
    assert ep.diverged and ep.resets == 2 and math.isnan(ep.fitness)
    with pytest.raises(AssertionError, match="keeps resetting"):
        _hand_rolled(body, np.zeros(4), "rotation", REFERENCE, physics, 2.0)


def test_divergence_ends_the_episode_without_autoreset(tmp_path, monkeypatch) -> None:
    """Without `autoreset` (clean) the runner stops at the reset, marks the episode and scores it NaN
    (SPEC row 20 ranks it last)."""
    monkeypatch.chdir(tmp_path)
    body = golden_body()
    assert not CLEAN.autoreset
    ep = run_episode(body, np.full(4, 10.0), "rotation", dataclasses.replace(REFERENCE, autoreset=False), EULER, 4.0)
    assert ep.diverged and ep.resets == 1 and math.isnan(ep.fitness)
    assert np.isnan(ep.positions[-1]).all() and np.isfinite(ep.positions[1]).all()


@pytest.mark.parametrize("sem", [REFERENCE, CLEAN], ids=["reference", "clean"])
def test_steering_counter_tests_the_square_in_both_profiles(sem, monkeypatch) -> None:
    """SPEC §7.1 step 1 and §0: the controller's own counter uses the target's square whatever the
    profile's fitness rule (row 8); a point in the square's corner is outside clean's 0.1-m disc."""
    corner = np.array([1.0 + 0.09, -1.0 - 0.09])
    assert tasks.advance_target(0, corner, "square") == 1 and tasks.advance_target(0, corner, "distance") == 0
    rules = []
    real = tasks.advance_target

    def spy(i, xy, rule="square", xp=np):
        rules.append(rule)
        return real(i, xy, rule, xp=xp)

    monkeypatch.setattr(tasks, "advance_target", spy)
    body = golden_body()
    run_episode(body, params_for(body, 1), "navigation", sem, CHEAP, duration=1.0)
    assert rules and set(rules) == {"square"}
