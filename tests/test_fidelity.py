"""The fidelity study: the bootstrap intervals of `benchmarks/fidelity.py compare`, and the fast defaults against the committed summaries."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
from fidelity import main, spearman_interval  # noqa: E402

from mjxevo.config import PHYSICS_PRESETS, fast_physics  # noqa: E402


def test_interval_of_a_perfect_ranking_is_one():
    ref = np.arange(50.0)
    assert spearman_interval(ref, 2 * ref + 1, resamples=200) == pytest.approx((1.0, 1.0))


def test_interval_holds_the_population_value_and_narrows_with_more_pairs():
    rng = np.random.default_rng(1)
    intervals = []
    for n in (100, 1600):
        ref = rng.normal(size=n)
        cand = ref + rng.normal(size=n)  # population Spearman of this pair: 6/pi * asin(0.5 / sqrt(2)) ~ 0.69
        lo, hi = spearman_interval(ref, cand, resamples=500)
        assert lo < 0.69 < hi
        intervals.append(hi - lo)
    assert intervals[1] < intervals[0] / 2  # width ~ 1/sqrt(n): about a quarter at 16 times the pairs


def test_difference_from_itself_is_zero_and_from_a_worse_candidate_positive():
    rng = np.random.default_rng(2)
    ref = rng.normal(size=400)
    good, bad = ref + 0.1 * rng.normal(size=400), ref + rng.normal(size=400)
    assert spearman_interval(ref, good, good, resamples=200) == pytest.approx((0.0, 0.0))
    lo, hi = spearman_interval(ref, bad, good, resamples=500)  # good minus bad
    assert 0 < lo < hi


@pytest.mark.parametrize("task", ["rotation", "navigation"])
def test_fast_default_keeps_issue_3s_rank_correlation_in_the_committed_study(task):
    """Each fast default (less MJX's contact cap, which C MuJoCo ignores) has Spearman >= 0.9 against
    the reference in the committed 800-pair study, as issue 3 requires."""
    summary = json.loads((Path(__file__).parent.parent / "benchmarks" / "results" / f"fidelity_{task}_800_summary.json").read_text())
    assert summary["task"] == task and summary["pairs"] >= 800
    default = dataclasses.replace(fast_physics(task), max_contact_points=None)
    rows = [r for r in summary["rows"] if PHYSICS_PRESETS[r["physics_preset"]] == default]
    assert len(rows) == 1
    assert rows[0]["spearman"] >= 0.9 and rows[0]["nonfinite"] == 0


def _run(monkeypatch, *argv: str) -> None:
    monkeypatch.setattr(sys, "argv", ["fidelity.py", "run", "--task", "rotation", "--duration", "0.6", "--workers", "1", *argv])
    main()


def test_extend_simulates_only_the_new_pairs_and_matches_one_run(tmp_path, monkeypatch):
    small, grown, whole = tmp_path / "2.json", tmp_path / "3.json", tmp_path / "3w.json"
    _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "2", "--out", str(small))
    _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "3", "--extend", str(small), "--out", str(grown))
    _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "3", "--out", str(whole))
    g, w, s = (json.loads(p.read_text()) for p in (grown, whole, small))
    assert g["fitness"] == w["fitness"] and g["fitness"][:2] == s["fitness"] and len(set(g["fitness"])) == 3
    assert [part["pairs"] for part in g["parts"]] == [2, 1]
    assert g["wall_s"] == pytest.approx(sum(part["wall_s"] for part in g["parts"]))


def test_extend_refuses_another_study(tmp_path, monkeypatch):
    small = tmp_path / "2.json"
    _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "2", "--out", str(small))
    with pytest.raises(SystemExit, match="field 'physics'"):
        _run(monkeypatch, "--physics", "implicit3ms_floor", "--pairs", "3", "--extend", str(small), "--out", str(tmp_path / "x.json"))
    with pytest.raises(SystemExit, match="has 2 pairs already"):
        _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "2", "--extend", str(small), "--out", str(tmp_path / "x.json"))
    with pytest.raises(SystemExit, match="no such file"):
        _run(monkeypatch, "--physics", "fast_rotation", "--pairs", "3", "--extend", str(tmp_path / "none.json"), "--out", str(tmp_path / "x.json"))


def test_compare_on_the_first_pairs(tmp_path, monkeypatch):
    """--pairs N ranks only the first N pairs of the reference and of each candidate."""
    def write(name, fitness):
        path = tmp_path / name
        path.write_text(json.dumps({"task": "navigation", "seed": 0, "physics_preset": name[:-5], "engine": "cpu",
                                    "fitness": fitness, "wall_s": 1.0}))
        return str(path)

    ref = write("reference.json", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    cand = write("implicit1ms_floor.json", [1.0, 2.0, 3.0, 4.0, 6.0, 5.0, 9.0])  # agrees on the first 4, not after
    out = tmp_path / "summary.json"
    monkeypatch.setattr(sys, "argv", ["fidelity.py", "compare", ref, cand, "--pairs", "4", "--resamples", "50", "--out", str(out)])
    main()
    summary = json.loads(out.read_text())
    assert summary["pairs"] == 4 and summary["rows"][0]["spearman"] == pytest.approx(1.0)
    monkeypatch.setattr(sys, "argv", ["fidelity.py", "compare", ref, cand, "--resamples", "50", "--out", str(out)])
    main()
    assert json.loads(out.read_text())["rows"][0]["spearman"] < 1.0
    short = write("implicit2ms_floor.json", [1.0, 2.0, 3.0])
    for argv, message in ((["--pairs", "7"], "has 6 pairs"), (["--pairs", "0"], "must be at least 1"),
                          ([short, "--pairs", "4"], "3 pairs, 4 are compared")):
        monkeypatch.setattr(sys, "argv", ["fidelity.py", "compare", ref, cand, *argv])
        with pytest.raises(SystemExit, match=message):
            main()
