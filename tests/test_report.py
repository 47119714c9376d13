"""mjxevo report: the per-generation averages over runs and their bands against hand-computed values,
the pooled last generation, the CSV tables, the figures, and errors on bad input."""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import sqlite3
import warnings

import numpy as np
import pytest

from mjxevo import report
from mjxevo.body import develop
from mjxevo.body import genotype as body_genotype
from mjxevo.cli import main
from mjxevo.store import DESCRIPTOR_KEYS, GenerationRecord, IndividualRecord, ResultsDB, ResultsDBError

NAN, INF = math.nan, math.inf


def _config(name, task, reproduction, inheritance, **extra):
    # The shape ExperimentConfig.to_dict stores: the profile sits in the semantics.
    return dict(name=name, task=task, brain_reproduction=reproduction, inheritance=inheritance,
                semantics=dict(profile="reference"), engine="cpu", **extra)


NAV = _config("nav-a", "navigation", "asexual", "darwinian")
ROT = _config("rot-s", "rotation", "sexual", "lamarckian")


@functools.cache
def _genome(iid):
    return body_genotype.serialize(body_genotype.random_initial_genome(np.random.default_rng(iid)))


def _ind(iid, gen, start, final, parents=()):
    return IndividualRecord(
        individual_id=iid, generation_born=gen, parents=parents, body_genome=_genome(iid),
        brain_genotype=np.zeros(4), starting_fitness=start, final_fitness=final, num_hinges=iid % 3,
        descriptors=dict(absolute_size=iid + 1, proportion=0.5, num_bricks=iid, rel_num_limbs=0.25,
                         symmetry=0.0, branching=1.0, coverage=0.75),
        learning_curve=np.zeros(0),
    )


def _write(db, config, seed, means, bests, finals):
    """A run of 3-robot populations: generation 0 holds ids 0-2, generation g adds ids 3g..3g+2 and keeps
    [3g, 3g-3, 3g+1] (a child, a survivor, a child). finals[g] are the members' final fitness in rank order;
    starting fitness is final - 1. means/bests are the generations rows (as the run computes them)."""
    run = db.run_id(f"{config['name']}/seed{seed}", seed, config, {"mjxevo": "test"})
    for g, (m, b, f) in enumerate(zip(means, bests, finals)):
        if g == 0:
            new, pop = [_ind(i, 0, f[i] - 1, f[i]) for i in range(3)], (0, 1, 2)
        else:
            pop = (3 * g, 3 * g - 3, 3 * g + 1)
            new = [_ind(3 * g, g, f[0] - 1, f[0], (pop[1], pop[1] + 1)), _ind(3 * g + 1, g, f[2] - 1, f[2], (pop[1], pop[1] + 1)),
                   _ind(3 * g + 2, g, 0.0, -5.0, (pop[1], pop[1] + 1))]
            # the survivor's final fitness is whatever it was born with; the test's finals[g][1] repeats it
        traj = np.column_stack([np.linspace(0, 0.5 * (seed + 1), 5), np.linspace(0, -0.5, 5), np.full((5, 5), 0.1)])
        db.write_generation(run, GenerationRecord(g, tuple(new), pop, b, m, 1.0, 10, 0, (pop[0], traj)))
    return run


@pytest.fixture
def files(tmp_path):
    """Condition nav-a in one file (seeds 0-2, 2 generations); rot-s in another, seed 0 with 2
    generations and seed 5 still at generation 0."""
    a, b = tmp_path / "a" / "results.sqlite", tmp_path / "b.sqlite"
    with ResultsDB(a) as db:
        _write(db, NAV, 0, [1.0, 2.0], [2.0, 4.0], [[1.0, 2.0, 3.0], [4.0, 1.0, 0.5]])
        _write(db, NAV, 1, [2.0, 3.0], [3.0, 5.0], [[1.5, 2.5, 3.5], [5.0, 1.5, NAN]])
        _write(db, NAV, 2, [3.0, -INF], [4.0, 6.0], [[2.0, 3.0, 4.0], [6.0, 2.0, 1.0]])
    with ResultsDB(b) as db:
        _write(db, ROT, 0, [0.5, 0.25], [1.0, 2.0], [[0.0, 0.5, 1.0], [2.0, 0.0, 0.1]])
        _write(db, ROT, 5, [1.5], [3.0], [[1.0, 1.5, 3.0]])
    return a, b


def test_mean_ci95_by_hand():
    m, half, n, bad = report.mean_ci95([1.0, 2.0, 3.0, NAN, -INF])
    assert (m, n, bad) == (2.0, 3, 2)
    assert half == pytest.approx(1.96 * 1.0 / math.sqrt(3), rel=1e-12)  # sample std of 1, 2, 3 is 1
    assert math.isnan(report.mean_ci95([4.0])[1]) and report.mean_ci95([4.0])[0] == 4.0
    assert math.isnan(report.mean_ci95([NAN])[0]) and report.mean_ci95([])[2:] == (0, 0)


def test_fitness_by_generation_averages_runs(files):
    conds = report.conditions(report.load_runs([files[0].parent, files[1]]))  # a folder is read as its results.sqlite
    assert [(c.name, c.task, c.brain_reproduction, c.inheritance, c.profile) for c in conds] == [
        ("nav-a", "navigation", "asexual", "darwinian", "reference"),
        ("rot-s", "rotation", "sexual", "lamarckian", "reference"),
    ]
    nav, rot = conds
    g0, g1 = report.fitness_by_generation(nav)
    assert (g0["runs"], g0["mean_final_fitness"], g0["best_final_fitness"], g0["best_of_runs"]) == (3, 2.0, 3.0, 4.0)
    assert g0["mean_ci95"] == pytest.approx(1.96 / math.sqrt(3)) and g0["best_ci95"] == pytest.approx(1.96 / math.sqrt(3))
    # generation 1: seed 2's -inf mean is left out and counted; the best column keeps all three
    assert (g1["runs"], g1["mean_final_fitness"], g1["nonfinite_runs"]) == (3, 2.5, 1)
    assert g1["mean_ci95"] == pytest.approx(1.96 * math.sqrt(0.5) / math.sqrt(2))
    assert (g1["best_final_fitness"], g1["best_of_runs"]) == (5.0, 6.0)
    # rot-s: seed 5 stopped at generation 0, so the last common generation is 0 and generation 1 has one run
    assert rot.last_generation == 0 and nav.last_generation == 1
    r0, r1 = report.fitness_by_generation(rot)
    assert (r0["runs"], r0["mean_final_fitness"]) == (2, 1.0)
    assert r0["mean_ci95"] == pytest.approx(1.96 * math.sqrt(0.5) / math.sqrt(2))
    assert (r1["runs"], r1["mean_final_fitness"]) == (1, 0.25) and math.isnan(r1["mean_ci95"])


def test_last_population_and_population_rows(files):
    nav, rot = report.conditions(report.load_runs(files))
    pooled = report.last_population(nav)  # generation 1 of seeds 0, 1, 2, in rank order
    np.testing.assert_array_equal(pooled, [4.0, 1.0, 0.5, 5.0, 1.5, NAN, 6.0, 2.0, 1.0])
    np.testing.assert_array_equal(report.last_population(rot), [0.0, 0.5, 1.0, 1.0, 1.5, 3.0])
    rows = report.population_rows(nav)
    assert len(rows) == 3 * 2 * 3
    row = rows[3]  # seed 0, generation 1, rank 0: child 3
    assert (row["seed"], row["generation"], row["rank"], row["individual_id"], row["generation_born"]) == (0, 1, 0, 3, 1)
    assert (row["starting_fitness"], row["final_fitness"], row["learning_delta"]) == (3.0, 4.0, 1.0)
    assert rows[4]["individual_id"] == 0 and rows[4]["generation_born"] == 0  # the survivor
    assert (row["num_hinges"], row["absolute_size"], row["num_bricks"]) == (0, 4, 3)


def test_last_generation_tests_by_hand(tmp_path):
    with ResultsDB(tmp_path / "r.sqlite") as db:
        _write(db, dict(NAV, name="nav-x"), 0, [2.0], [3.0], [[1.0, 2.0, 3.0]])
        _write(db, dict(NAV, name="nav-y"), 0, [5.0], [6.0], [[4.0, 5.0, 6.0]])
        _write(db, dict(NAV, name="nav-y"), 1, [7.0], [7.0], [[7.0, NAN, NAN]])
        _write(db, ROT, 0, [0.0], [0.0], [[0.0, 1.0, 2.0]])  # another task: never paired
    (row,) = report.last_generation_tests(report.conditions(report.load_runs([tmp_path / "r.sqlite"])))
    assert (row["condition_a"], row["condition_b"], row["n_a"], row["n_b"], row["mean_a"], row["mean_b"]) == (
        "nav-x", "nav-y", 3, 4, 2.0, 5.5)
    # Welch on [1, 2, 3] and [4, 5, 6, 7]: variances 1 and 5/3, so SE² = 1/3 + 5/12 = 3/4
    from scipy.stats import t as student_t
    se2a, se2b = 1 / 3, 5 / 12
    df = (se2a + se2b) ** 2 / (se2a**2 / 2 + se2b**2 / 3)
    assert row["welch_p"] == pytest.approx(2 * student_t.sf(3.5 / math.sqrt(0.75), df), rel=1e-10)
    # Mann-Whitney, exact: the samples do not overlap, 2 of the C(7, 3) = 35 rank splits are as extreme
    assert row["mann_whitney_p"] == pytest.approx(2 / 35, rel=1e-10)


def test_best_bodies_of_the_last_generation(files, tmp_path):
    nav, rot = report.conditions(report.load_runs(files))
    best = report.best_members(nav)  # generation 1 pooled: 4, 1, 0.5 | 5, 1.5, nan | 6, 2, 1
    assert [(r.seed, m["final_fitness"]) for r, m in best] == [(2, 6.0), (1, 5.0), (0, 4.0), (2, 2.0), (1, 1.5)]
    fig = report.plot_best_bodies(nav, tmp_path / "b.png")
    for ax, (r, m) in zip(fig.axes, best):
        body = develop(body_genotype.deserialize(_genome(m["individual_id"])), "argmin")
        assert len(ax.patches) == body.num_modules  # one cell per module
        assert f"#{m['individual_id']}" in ax.get_title()
    assert len(report.best_members(rot)) == 5 and len(report.best_members(rot, 2)) == 2


def test_best_bodies_are_each_their_own_runs(tmp_path):
    """Two runs of one condition in one file number their robots alike; each drawn body is its own
    run's genome developed with its own run's CPPN rule (seed 1 overrides it)."""
    path = tmp_path / "r.sqlite"
    argmax = dict(NAV, semantics=dict(profile="reference", cppn_rule="argmax"))
    genomes, rules = {}, {0: "argmin", 1: "argmax"}
    # random initial genomes whose module counts tell their run's rule and genome from the other run's
    rngs = {(0, 0): 111, (0, 1): 121, (0, 2): 141, (1, 0): 109, (1, 1): 116, (1, 2): 118}
    with ResultsDB(path) as db:
        for seed, config in ((0, NAV), (1, argmax)):
            run = db.run_id(f"nav-a/seed{seed}", seed, config, {"mjxevo": "test"})
            inds = []
            for i in range(3):
                genomes[seed, i] = body_genotype.serialize(body_genotype.random_initial_genome(np.random.default_rng(rngs[seed, i])))
                inds.append(dataclasses.replace(_ind(i, 0, 0.0, 2.0 * i + seed), body_genome=genomes[seed, i]))
            db.write_generation(run, GenerationRecord(0, tuple(inds), (2, 1, 0), 4.0 + seed, 2.0 + seed, 1.0, 3, 0, None))

    def modules(seed, i, rule):
        return develop(body_genotype.deserialize(genomes[seed, i]), rule).num_modules

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the runs' configs differ (averaged with a warning)
        (nav,) = report.conditions(report.load_runs([path]))
    best = report.best_members(nav)
    assert [(r.seed, m["individual_id"]) for r, m in best] == [(1, 2), (0, 2), (1, 1), (0, 1), (1, 0)]
    for r, m in best:  # a drawing with the other run's rule, or its robot of the same id, has another count
        right, i = modules(r.seed, m["individual_id"], rules[r.seed]), m["individual_id"]
        assert right != modules(r.seed, i, rules[1 - r.seed]) and right != modules(1 - r.seed, i, rules[r.seed])
    fig = report.plot_best_bodies(nav, tmp_path / "b.png")
    assert [len(ax.patches) for ax in fig.axes[:5]] == [modules(r.seed, m["individual_id"], rules[r.seed]) for r, m in best]
    assert (tmp_path / "b.png").stat().st_size > 0
    with ResultsDB(path, readonly=True) as db:  # the drawing went to its own file, the results are intact
        assert len(db.runs()) == 2


def test_rerun_best_paths_pad_runs_of_other_lengths(files, tmp_path, monkeypatch):
    # the reruns themselves are tested on real runs (test_rerun.py); here their stacking: best first,
    # shorter paths padded with NaN at the end, the padding (not a NaN inside a path) left out of the figure
    import mjxevo.rerun

    calls = []

    def fake(path, run, individual):
        calls.append((run, individual))
        n = 3 if run.endswith("seed1") else 5
        xy = np.column_stack([np.arange(n) + individual, -np.arange(n) * 0.1])
        if run.endswith("seed2"):  # seed 2's best: a NaN inside its path
            xy[1] = np.nan
        return xy

    monkeypatch.setattr(mjxevo.rerun, "rerun_path", fake)
    nav, _ = report.conditions(report.load_runs(files))
    paths, best = report.rerun_best_paths(nav, 3)
    assert calls == [(r.name, m["individual_id"]) for r, m in best] and [r.seed for r, _ in best] == [2, 1, 0]
    assert paths.shape == (3, 2, 5)
    np.testing.assert_array_equal(paths[1, :, :3], fake(str(best[1][0].path), "nav-a/seed1", best[1][1]["individual_id"]).T)
    assert np.isnan(paths[1, :, 3:]).all() and np.isnan(paths[0, :, 1]).all() and np.isfinite(paths[2]).all()
    fig = report.plot_trajectories(nav, tmp_path / "t.png", paths)
    lines = fig.axes[0].lines
    assert len(lines) == 3 * 3 + 1  # a path and its two ends per robot, then the start's placeholder
    assert [len(line.get_xdata()) for line in lines[0:9:3]] == [5, 3, 5]  # each path to its last finite sample
    assert [tuple(line.get_xdata()) for line in lines[2:9:3]] == [(paths[k, 0, n - 1],) for k, n in enumerate((5, 3, 5))]
    assert "the 3 best robots of generation 1, rerun" in fig.axes[0].get_title()


def test_members_follow_population_order(files):
    with ResultsDB(files[0]) as db:
        run = db.runs()[1]["run_id"]
        members = db.members(run)
        for g in (0, 1):
            assert [m["individual_id"] for m in members if m["generation"] == g] == db.population(run, g)
        m = members[5]
        ind = db.individual(run, m["individual_id"])
        assert math.isnan(m["final_fitness"]) and math.isnan(ind.final_fitness)
        assert {k: m[k] for k in DESCRIPTOR_KEYS} == ind.descriptors
        with pytest.raises(KeyError, match="no run with run_id 99"):
            db.members(99)


def test_cli_writes_tables_and_figures(files, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(files[0]), str(files[1]), "--out", str(out)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [(x["condition"], x["runs"], x["seeds"], x["generation"]) for x in lines] == [
        ("nav-a", 3, [0, 1, 2], 1), ("rot-s", 2, [0, 5], 0)]
    assert lines[0]["mean_final_fitness"] == 2.5 and lines[0]["population_nonfinite"] == 1
    names = sorted(p.name for p in out.iterdir())
    assert names == ["best_bodies_nav-a.png", "best_bodies_rot-s.png", "fitness_by_generation.csv", "fitness_navigation.png", "fitness_rotation.png",
                     "last_generation_navigation.png", "last_generation_rotation.png", "last_generation_tests.csv",
                     "population.csv", "trajectories_nav-a.png"]
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    with open(out / "fitness_by_generation.csv") as f:
        table = list(csv.DictReader(f))
    assert [(r["condition"], r["generation"], r["runs"]) for r in table] == [
        ("nav-a", "0", "3"), ("nav-a", "1", "3"), ("rot-s", "0", "2"), ("rot-s", "1", "1")]
    assert float(table[1]["mean_final_fitness"]) == 2.5 and table[3]["mean_ci95"] == "nan"
    with open(out / "population.csv") as f:
        pop = list(csv.DictReader(f))
    assert len(pop) == 18 + 6 + 3 and pop[11]["final_fitness"] == "nan" and pop[11]["learning_delta"] == "nan"

    # CSV only, into report/ beside the first file by default
    assert main(["report", str(files[0].parent), "--no-plots"]) == 0
    assert sorted(p.name for p in (files[0].parent / "report").iterdir()) == [
        "fitness_by_generation.csv", "last_generation_tests.csv", "population.csv"]
    with open(files[0].parent / "report" / "last_generation_tests.csv") as f:
        assert list(csv.DictReader(f)) == []  # one condition: no pair


def test_bad_input_is_named(files, tmp_path, capsys):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    foreign = tmp_path / "foreign.sqlite"
    sqlite3.connect(foreign).execute("CREATE TABLE t (x)").connection.close()
    no_runs = tmp_path / "none.sqlite"
    ResultsDB(no_runs).close()
    for args, message in [
        ([tmp_path / "missing.sqlite"], "missing.sqlite: no such results file"),
        ([tmp_path], "no such results file"),  # a folder without results.sqlite
        ([empty], "empty.sqlite: empty file"),
        ([foreign], "foreign.sqlite: an SQLite database but not an mjxevo results database"),
        ([no_runs], "none.sqlite: holds no runs"),
        ([files[0], files[0]], "'nav-a/seed0' .* is also in"),
    ]:
        with pytest.raises(ResultsDBError, match=message):
            report.load_runs(args)
    assert main(["report", str(tmp_path / "missing.sqlite")]) == 2
    assert "no such results file" in capsys.readouterr().err
    # one condition name over runs of two tasks would average unlike numbers
    other = tmp_path / "other.sqlite"
    with ResultsDB(other) as db:
        _write(db, dict(NAV, task="rotation"), 7, [1.0], [1.0], [[1.0, 1.0, 1.0]])
    with pytest.raises(ResultsDBError, match="seed 7 differs from seed 0 .* in task"):
        report.conditions(report.load_runs([files[0], other]))
    # other config differences (here the engine) are averaged, with a warning
    with ResultsDB(other) as db:
        _write(db, dict(NAV, name="nav-b"), 0, [1.0], [1.0], [[1.0, 1.0, 1.0]])
        _write(db, dict(NAV, name="nav-b", engine="mjx"), 1, [3.0], [3.0], [[1.0, 1.0, 1.0]])
    conds = report.conditions([r for r in report.load_runs([other]) if r.condition == "nav-b"])
    assert report.fitness_by_generation(conds[0])[0]["mean_final_fitness"] == 2.0
    assert "differs from seed 0 in engine; averaged together" in capsys.readouterr().err


def test_inputs_are_left_as_they_were(files, tmp_path):
    before = files[0].read_bytes()
    report.write_report([files[0]], tmp_path / "r", plots=False)
    assert files[0].read_bytes() == before
    bare = tmp_path / "bare.sqlite"  # an SQLite file without tables is not given mjxevo's schema
    sqlite3.connect(bare).execute("PRAGMA user_version = 7").connection.close()
    before = bare.read_bytes()
    with pytest.raises(ResultsDBError, match="bare.sqlite: holds no tables"):
        report.load_runs([bare])
    assert bare.read_bytes() == before


def test_runs_without_generations_or_trajectories(tmp_path, capsys):
    path = tmp_path / "r.sqlite"
    with ResultsDB(path) as db:
        db.run_id("nav-a/seed9", 9, NAV, {})  # created by a sweep that has not written generation 0 yet
    with pytest.raises(ResultsDBError, match="no run has a generation written yet"):
        report.load_runs([path])
    with ResultsDB(path) as db:
        run = db.run_id("nav-a/seed3", 3, NAV, {})
        db.write_generation(run, GenerationRecord(0, tuple(_ind(i, 0, 0.0, 1.0) for i in range(3)), (0, 1, 2),
                                                  1.0, 1.0, 1.0, 10, 0, None))
    (cond,) = report.conditions(report.load_runs([path]))
    assert [r.seed for r in cond.runs] == [3]
    assert "'nav-a/seed9' has no generation yet; left out" in capsys.readouterr().err
    fig = report.plot_trajectories(cond, tmp_path / "t.png")
    assert "has no trajectory for generation 0" in capsys.readouterr().err
    (ax,) = fig.axes
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= -0.1 and x1 >= 1.1 and y0 <= -2.1 and y1 >= 0.0  # the start and both targets in view
    assert "0 of 1 runs" in ax.get_title()
    # one run: no band, printed as null in strict JSON
    assert main(["report", str(path), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert json.loads(line)["mean_ci95"] is None and "NaN" not in line


def test_constant_samples_give_nan_without_warnings(tmp_path):
    with ResultsDB(tmp_path / "r.sqlite") as db:
        _write(db, dict(NAV, name="nav-x"), 0, [1.0], [1.0], [[1.0, 1.0, 1.0]])
        _write(db, dict(NAV, name="nav-y"), 0, [1.0], [1.0], [[1.0, 1.0, 1.0]])
    conds = report.conditions(report.load_runs([tmp_path / "r.sqlite"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (row,) = report.last_generation_tests(conds)
    assert math.isnan(row["welch_p"]) and row["mann_whitney_p"] == 1.0
