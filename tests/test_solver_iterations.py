"""benchmarks/solver_iterations.py: the per-step solver iterations of C MuJoCo episodes and their batch maximum."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
from fidelity import make_pairs  # noqa: E402
from solver_iterations import episode_iterations, expected_batch_max, summarize  # noqa: E402

from mjxevo.config import PHYSICS_PRESETS  # noqa: E402
from mjxevo.sim.timing import episode_schedule  # noqa: E402


def test_summary_of_a_hand_made_batch():
    per = [np.array([1, 1, 4, 2]), np.array([2, 1, 1, 1, 3]), np.array([2, 1, 1, 0])]  # the second is reset: left out
    s = summarize(per, steps=4, cap=4, launches={"launches_outside_solver_loop": 76, "memsets_and_copies_per_step": 20,
                                                  "launches_per_solver_iteration": 10})
    assert (s["episodes_kept"], s["episodes_left_out"]) == (2, 1)
    assert s["batch_max_histogram"] == {1: 1, 2: 2, 4: 1}  # per-step max: 2, 1, 4, 2
    assert s["batch_max_mean"] == pytest.approx(2.25)
    assert s["histogram"] == {0: 1, 1: 4, 2: 2, 4: 1}
    assert s["mean"] == pytest.approx(12 / 8) and s["max"] == 4
    assert s["at_cap_fraction"] == pytest.approx(1 / 8)
    assert s["warp_nodes_per_step_estimate"] == pytest.approx(96 + 22.5)
    with pytest.raises(ValueError, match="no episode took the schedule's 5 steps"):
        summarize(per[:1], steps=5, cap=4, launches=None)


def test_an_episode_counts_every_step_within_the_cap():
    (text, params), = make_pairs(1, 0)
    preset, duration = "fast_rotation", 0.6
    iters = episode_iterations(text, params, "rotation", preset, duration)
    assert len(iters) == episode_schedule(duration, PHYSICS_PRESETS[preset].timestep).num_steps
    assert iters.min() >= 0 and 1 <= iters.max() <= PHYSICS_PRESETS[preset].iterations  # 0: a step with no constraint to solve


@pytest.mark.slow
def test_a_warp_episode_keeps_the_runner_schedule_and_the_cap():
    pytest.importorskip("warp")
    (text, params), = make_pairs(1, 0)
    preset, duration = "implicit05ms_floor", 0.05
    c = episode_iterations(text, params, "navigation", preset, duration)
    w = episode_iterations(text, params, "navigation", preset, duration, impl="warp-cpu")
    assert len(w) == len(c) == episode_schedule(duration, PHYSICS_PRESETS[preset].timestep).num_steps
    assert w.min() >= 0 and 1 <= w.max() <= PHYSICS_PRESETS[preset].iterations


def test_the_expected_batch_max_of_independent_draws():
    batch = np.array([[1, 0, 2], [3, 0, 2]])  # 2 episodes, 3 steps
    # step 0: one draw averages 2, two draws give 3 unless both are 1 (1/4): 2.5; steps 1, 2: constant
    assert expected_batch_max(batch, 1) == pytest.approx((2 + 0 + 2) / 3)
    assert expected_batch_max(batch, 2) == pytest.approx((2.5 + 0 + 2) / 3)
    assert expected_batch_max(batch, 1000) == pytest.approx((3 + 0 + 2) / 3)
    assert expected_batch_max(np.zeros((4, 5), dtype=int), 8) == 0.0
    # windows of 2 steps pool steps 0-1 ({1, 3, 0, 0}) and step 2 alone: one draw is still the mean
    assert expected_batch_max(batch, 1, window=2) == pytest.approx((2 + 0 + 2) / 3)
    assert expected_batch_max(batch, 2, window=2) == pytest.approx((2 * (1 - 0.5 ** 2 + 1 - 0.75 ** 2 + 1 - 0.75 ** 2) + 2) / 3)
    s = summarize([np.array([1, 2]), np.array([3, 2]), np.array([1, 1]), np.array([1, 2])], steps=2, cap=4, launches=None,
                  batch_sizes=(8,))
    assert s["batch_max_mean_extrapolated"]["1"]["check"]["halves"] == pytest.approx([(1 + 2 * 0.9375 + 2) / 2, (1 + 1.9375) / 2])
    assert s["batch_max_mean_extrapolated"]["1"]["8"] == pytest.approx((1 + 2 * (1 - 0.75 ** 8) + 1 + (1 - 0.25 ** 8)) / 2)
