"""mjxevo rerun and report on a real (tiny) CPU run: a rerun of a stored robot repeats its learning's
best episode exactly on the engine it learned on, and the report's tables agree with the stored
individuals."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mjxevo.cli import main
from mjxevo.rerun import rerun
from mjxevo.store import ResultsDB

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """4 + 2 robots, 2 generations, RevDE 4 x 3, 2-s navigation episodes (steering on) on C MuJoCo."""
    tmp = tmp_path_factory.mktemp("tiny")
    smoke = (ROOT / "configs" / "smoke.yaml").read_text()
    cfg = tmp / "tiny.yaml"
    cfg.write_text(smoke.replace("name: smoke", "name: tiny-nav").replace("task: rotation", "task: navigation")
                   .replace("population_size: 6", "population_size: 4").replace("offspring_size: 3", "offspring_size: 2"))
    out = tmp / "out"
    assert main(["run", str(cfg), "--seed", "3", "--out", str(out), "--quiet"]) == 0
    return out


def test_rerun_repeats_every_learned_robot_exactly(tiny_run, capsys):
    with ResultsDB(tiny_run / "results.sqlite", readonly=True) as db:
        (run,) = db.runs()
        inds = db.individuals(run["run_id"])
        bests = {db.trajectory(run["run_id"], g["generation"])[0] for g in db.generations(run["run_id"])}
    learned = [i for i in inds if i.num_hinges > 0]
    assert learned, "the tiny run should hold robots with hinges"
    for ind in inds:
        r = rerun(tiny_run, individual=ind.individual_id)
        s = r.summary()
        assert (s["run"], s["individual"], s["task"], s["engine"], s["hinges"]) == (
            "tiny-nav/seed3", ind.individual_id, "navigation", "cpu", ind.num_hinges)
        assert s["samples"] == 11  # 2 s at 5 Hz: t = 0, 0.2, ..., 1.8 and the final sample (SPEC §1.7)
        if ind.num_hinges > 0:
            assert s["same_fitness"] and s["rerun_fitness"] == ind.final_fitness
        else:  # never simulated for fitness (SPEC §4.2): stored 0, the rerun is an episode at rest
            assert ind.final_fitness == 0.0
        if ind.individual_id in bests:
            assert s["trajectory_max_abs_diff"] == 0.0
        else:
            assert "trajectory_max_abs_diff" not in s
    # the default is the run's best by final fitness, with its stored trajectory
    assert main(["rerun", str(tiny_run), "--write-genome", str(tiny_run / "g.txt"), "--write-brain", str(tiny_run / "b.npy"),
                 "--trajectory", str(tiny_run / "t.npz"), "--mjcf", str(tiny_run / "m.xml")]) == 0
    summary = json.loads(capsys.readouterr().out)
    best = max(inds, key=lambda i: i.final_fitness)
    assert summary["individual"] == best.individual_id and summary["same_fitness"]
    assert summary["trajectory_max_abs_diff"] == 0.0
    np.testing.assert_array_equal(np.load(tiny_run / "b.npy"), best.brain_genotype)
    with np.load(tiny_run / "t.npz") as t:
        assert float(t["fitness"]) == best.final_fitness and t["positions"].shape == (11, 3)
    assert "<mujoco" in (tiny_run / "m.xml").read_text()
    assert main(["body", "--genome", str(tiny_run / "g.txt")]) == 0
    assert len(json.loads(capsys.readouterr().out)["dof_order"]) == best.num_hinges


def test_rerun_errors_name_the_run_and_individual(tiny_run, capsys):
    assert main(["rerun", str(tiny_run), "--individual", "999"]) == 2
    assert "run 'tiny-nav/seed3' has no individual 999" in capsys.readouterr().err
    assert main(["rerun", str(tiny_run), "--run", "other/seed0"]) == 2
    assert "no run 'other/seed0'; runs: tiny-nav/seed3" in capsys.readouterr().err


def test_report_tables_agree_with_the_stored_individuals(tiny_run, tmp_path, capsys):
    assert main(["report", str(tiny_run), "--out", str(tmp_path), "--no-plots"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    with open(tmp_path / "population.csv") as f:
        pop = list(csv.DictReader(f))
    with open(tmp_path / "fitness_by_generation.csv") as f:
        table = list(csv.DictReader(f))
    assert len(pop) == 2 * 4 and [r["generation"] for r in table] == ["0", "1"]
    for g in ("0", "1"):
        finals = [float(r["final_fitness"]) for r in pop if r["generation"] == g]
        finite = [x for x in finals if math.isfinite(x)]
        row = next(r for r in table if r["generation"] == g)
        # one run: the condition's mean and best are that run's population mean and best
        assert float(row["mean_final_fitness"]) == pytest.approx(sum(finite) / len(finite), rel=1e-12)
        assert float(row["best_final_fitness"]) == max(finals) and row["runs"] == "1" and row["mean_ci95"] == "nan"
    assert json.loads(line)["generation"] == 1
