"""The extrapolation of `benchmarks/bench_evolution.py` for a generation cut short."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
from bench_evolution import estimate_generation  # noqa: E402

ROT, NAV = ("mjx-warp#0", "rotation", 30.0), ("mjx-warp#0", "navigation", 60.0)


def _round(group, k, wall, compile_s=0.0, generation=0):
    return {"generation": generation, "group": list(group), "round": k, "wall_s": wall, "compile_s": compile_s,
            "run_s": wall - compile_s}


def test_missing_rounds_take_the_mean_run_time_of_the_full_rounds():
    rounds = [_round(ROT, 0, 50.0, compile_s=40.0), _round(ROT, 1, 12.0, compile_s=2.0), _round(ROT, 2, 10.0),
              _round(NAV, 0, 99.0, generation=1)]  # another generation's round is not counted
    est = estimate_generation(rounds, {ROT: 10}, 0, other_s=5.0)
    # measured 50 + 12 + 10, then 7 rounds at mean(10, 10) s of run time, plus 5 s outside rounds
    assert est["estimated_wall_s"] == pytest.approx(5.0 + 72.0 + 7 * 10.0)
    assert est["groups"]["mjx-warp#0/rotation/30.0"] == {"rounds_measured": 3, "rounds": 10,
                                                         "estimated_s": pytest.approx(142.0)}


def test_a_group_without_a_full_round_has_no_estimate():
    rounds = [_round(ROT, k, 10.0) for k in range(10)] + [_round(NAV, 0, 80.0)]
    est = estimate_generation(rounds, {ROT: 10, NAV: 10}, 0, other_s=1.0)
    assert est["estimated_wall_s"] is None
    assert est["groups"]["mjx-warp#0/rotation/30.0"]["estimated_s"] == pytest.approx(100.0)
    assert est["groups"]["mjx-warp#0/navigation/60.0"]["estimated_s"] is None
    finished = estimate_generation(rounds[:10], {ROT: 10}, 0, other_s=1.0)  # a finished group needs none
    assert finished["estimated_wall_s"] == pytest.approx(101.0)
