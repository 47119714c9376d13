"""mjxevo rerun and report on a real (tiny) CPU run: a rerun of a stored robot repeats its learning's
best episode exactly on the engine it learned on, and the report's tables agree with the stored
individuals."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from mjxevo.body import descriptors
from mjxevo.cli import main
from mjxevo.rerun import rerun
from mjxevo.store import ResultsDB

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One sweep of two runs on C MuJoCo, 4 + 2 robots, 2 generations, RevDE 4 x 3, 2-s episodes:
    reference navigation (steering on) and clean rotation (every semantics switch off its default)."""
    tmp = tmp_path_factory.mktemp("tiny")
    smoke = (ROOT / "configs" / "smoke.yaml").read_text().replace("population_size: 6", "population_size: 4").replace(
        "offspring_size: 3", "offspring_size: 2")
    nav, clean = tmp / "nav.yaml", tmp / "clean.yaml"
    nav.write_text(smoke.replace("name: smoke", "name: tiny-nav").replace("task: rotation", "task: navigation"))
    clean.write_text(smoke.replace("name: smoke", "name: tiny-clean").replace("profile: reference", "profile: clean")
                     .replace("brain_reproduction: sexual", "brain_reproduction: asexual"))
    out = tmp / "out"
    assert main(["sweep", str(nav), str(clean), "--seeds", "3", "--out", str(out), "--quiet"]) == 0
    return out


RUNS = ("tiny-nav/seed3", "tiny-clean/seed3")


def _stored(out):
    with ResultsDB(out / "results.sqlite", readonly=True) as db:
        result = {}
        for run in db.runs():
            rid = run["run_id"]
            bests = {db.trajectory(rid, g["generation"])[0] for g in db.generations(rid)}
            result[run["name"]] = (db.individuals(rid), bests)
        return result


def test_rerun_repeats_the_learned_robots_exactly(tiny_run):
    exact = 0
    for name, (inds, bests) in _stored(tiny_run).items():
        for ind in inds:
            r = rerun(tiny_run, name, ind.individual_id)
            s = r.summary()
            assert (s["run"], s["individual"], s["engine"], s["hinges"]) == (name, ind.individual_id, "cpu", ind.num_hinges)
            assert (s["task"], s["profile"]) == (("navigation", "reference") if "nav" in name else ("rotation", "clean"))
            assert s["samples"] == 11  # 2 s at 5 Hz: t = 0, 0.2, ..., 1.8 and the final sample (SPEC §1.7)
            d = dataclasses.asdict(descriptors(r.body, r.semantics.descriptor_grid))  # recomputed from the genome
            assert s["descriptors"] == {k: d[k] for k in s["descriptors"]} and len(s["descriptors"]) == 7
            if ind.num_hinges == 0:  # never simulated for fitness (SPEC §4.2)
                assert ind.final_fitness == 0.0 and s["same_fitness"] is None
            elif s["shared_genes"] == 0:  # else the stored genotype holds one value for two parameters
                assert s["same_fitness"] and s["rerun_fitness"] == ind.final_fitness
                if ind.individual_id in bests:
                    assert s["trajectory_max_abs_diff"] == 0.0
                exact += 1
            if ind.individual_id not in bests:
                assert "trajectory_max_abs_diff" not in s
    assert exact >= 4, "too few learned robots to compare"


def test_rerun_outputs_reproduce_with_simulate(tiny_run, tmp_path, capsys):
    files = {k: tmp_path / k for k in ("g.txt", "b.npy", "t.npz", "m.xml", "c.yaml")}
    assert main(["rerun", str(tiny_run), "--run", RUNS[1], "--write-genome", str(files["g.txt"]), "--write-brain",
                 str(files["b.npy"]), "--trajectory", str(files["t.npz"]), "--mjcf", str(files["m.xml"]),
                 "--write-config", str(files["c.yaml"])]) == 0
    summary = json.loads(capsys.readouterr().out)
    inds, _ = _stored(tiny_run)[RUNS[1]]
    best = max(inds, key=lambda i: i.final_fitness)  # the default: the run's best
    assert summary["individual"] == best.individual_id and summary["stored_final_fitness"] == best.final_fitness
    np.testing.assert_array_equal(np.load(files["b.npy"]), best.brain_genotype)
    assert files["g.txt"].read_text() == best.body_genome
    with np.load(files["t.npz"]) as t:
        assert float(t["fitness"]) == summary["rerun_fitness"] and t["positions"].shape == (11, 3)
    assert "<mujoco" in files["m.xml"].read_text()
    # the written episode config, genome and brain give simulate the rerun's episode, clean semantics included
    assert main(["simulate", "--config", str(files["c.yaml"]), "--genome", str(files["g.txt"]), "--brain", str(files["b.npy"])]) == 0
    simulated = json.loads(capsys.readouterr().out)
    assert (simulated["fitness"], simulated["profile"], simulated["task"]) == (summary["rerun_fitness"], "clean", "rotation")


def test_rerun_errors_and_stored_values(tiny_run, tmp_path, capsys):
    assert main(["rerun", str(tiny_run)]) == 2
    assert "holds 2 runs; pick one with --run: tiny-nav/seed3, tiny-clean/seed3" in capsys.readouterr().err
    assert main(["rerun", str(tiny_run), "--run", RUNS[0], "--individual", "999"]) == 2
    assert "run 'tiny-nav/seed3' has no individual 999" in capsys.readouterr().err
    assert main(["rerun", str(tiny_run), "--run", "other/seed0"]) == 2
    assert "no run 'other/seed0'; runs: tiny-nav/seed3, tiny-clean/seed3" in capsys.readouterr().err
    # a copy with an infinite final fitness and a config from before the semantics field autoreset
    copy = tmp_path / "results.sqlite"
    with ResultsDB(tiny_run / "results.sqlite", readonly=True) as db:
        rows = db.runs()
        inds = db.individuals(rows[1]["run_id"])
    src = sqlite3.connect(tiny_run / "results.sqlite")
    src.backup(dst := sqlite3.connect(copy))
    src.close()
    top = max(inds, key=lambda i: i.final_fitness)
    dst.execute("UPDATE individuals SET final_fitness = ? WHERE run_id = ? AND individual_id = ?",
                (math.inf, rows[1]["run_id"], top.individual_id))
    config = dict(rows[1]["config"], semantics={k: v for k, v in rows[1]["config"]["semantics"].items() if k != "autoreset"})
    dst.execute("UPDATE runs SET config_json = ? WHERE run_id = ?", (json.dumps(config), rows[1]["run_id"]))
    dst.commit()
    dst.close()
    r = rerun(copy, RUNS[1])
    assert r.individual.individual_id != top.individual_id  # +inf ranks last, as in the run (SPEC row 20)
    assert r.semantics.autoreset is False  # the missing field takes the clean profile's value
    assert main(["rerun", str(copy), "--run", RUNS[1], "--individual", str(top.individual_id)]) == 0
    line = capsys.readouterr().out
    summary = json.loads(line, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert summary["stored_final_fitness"] == "inf" and summary["same_fitness"] is False
    dst = sqlite3.connect(copy)
    dst.execute("UPDATE runs SET config_json = ? WHERE run_id = ?",
                (json.dumps({k: v for k, v in config.items() if k != "physics"}), rows[1]["run_id"]))
    dst.commit()
    dst.close()
    assert main(["rerun", str(copy), "--run", RUNS[1]]) == 2
    assert "run 'tiny-clean/seed3': the stored config has no 'physics'" in capsys.readouterr().err


def test_report_tables_agree_with_the_stored_individuals(tiny_run, tmp_path, capsys):
    assert main(["report", str(tiny_run), "--out", str(tmp_path), "--no-plots"]) == 0
    lines = capsys.readouterr().out.splitlines()
    with open(tmp_path / "population.csv") as f:
        pop = list(csv.DictReader(f))
    with open(tmp_path / "fitness_by_generation.csv") as f:
        table = list(csv.DictReader(f))
    assert len(pop) == 2 * 2 * 4 and [(r["condition"], r["generation"]) for r in table] == [
        ("tiny-nav", "0"), ("tiny-nav", "1"), ("tiny-clean", "0"), ("tiny-clean", "1")]
    for row in table:
        finals = [float(r["final_fitness"]) for r in pop if (r["condition"], r["generation"]) == (row["condition"], row["generation"])]
        finite = [x for x in finals if math.isfinite(x)]
        # one run: the condition's mean and best are that run's population mean and best
        assert float(row["mean_final_fitness"]) == pytest.approx(sum(finite) / len(finite), rel=1e-12)
        assert float(row["best_final_fitness"]) == max(finals) and row["runs"] == "1" and row["mean_ci95"] == "nan"
    assert [json.loads(x)["generation"] for x in lines] == [1, 1]


def test_report_reruns_the_best_robots_paths(tiny_run, tmp_path, capsys):
    # the paper's trajectory figure (acquire_trajectories.py): the K best of the last generation rerun on
    # C MuJoCo, saved as (K, 2, samples); on worker processes, each path is the in-process rerun's
    from mjxevo import report
    from mjxevo.rerun import rerun_path

    assert main(["report", str(tiny_run), "--out", str(tmp_path), "--rerun-best", "3", "--workers", "2"]) == 0
    assert "rerunning its 3 best robots of generation 1" in capsys.readouterr().err
    assert not list(tmp_path.glob("trajectories_tiny-clean*"))  # rotation: no paths
    paths = np.load(tmp_path / "trajectories_tiny-nav.npy")
    assert paths.shape == (3, 2, 11) and (tmp_path / "trajectories_tiny-nav.png").stat().st_size > 0
    (nav,) = [c for c in report.conditions(report.load_runs([tiny_run])) if c.name == "tiny-nav"]
    best = report.best_members(nav, 3)
    finals = [m["final_fitness"] for _, m in best]
    assert all(m["generation"] == 1 for _, m in best) and finals == sorted(finals, reverse=True)
    for k, (run, m) in enumerate(best):
        np.testing.assert_array_equal(paths[k], rerun_path(tiny_run, run.name, m["individual_id"]).T)
    with ResultsDB(tiny_run / "results.sqlite", readonly=True) as db:  # the generation's stored best path
        rid = next(r["run_id"] for r in db.runs() if r["name"] == RUNS[0])
        top, stored = db.trajectory(rid, 1)
    k = [m["individual_id"] for _, m in best].index(top)
    assert rerun(tiny_run, RUNS[0], top).shared_genes == 0  # this seed's best: else its rerun differs (test above)
    np.testing.assert_array_equal(paths[k], stored[:, :2].T)
    fig = report.plot_trajectories(nav, tmp_path / "t.png", paths)
    assert len(fig.axes[0].lines) == 1 + 3 * 3  # the start's placeholder, then a path and its two ends per robot
