"""The evolution loop (SPEC §4, §6): operators, inheritance, survivor selection, reproducibility and
resume. Most tests use a fake engine (fitness = a known function of the CPG parameters) so that the
loop's logic is tested without physics; the resume test runs the real smoke config on CPU MuJoCo."""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjxevo.body import descriptors, develop
from mjxevo.body import genotype as G
from mjxevo.brain import brain_layout, extract_params
from mjxevo.config import MAX_SEED, experiment_from_mapping
from mjxevo.evolve import population as P
from mjxevo.evolve.run import Sweep, engine_key, parse_seeds
from mjxevo.sim.engine import EngineResult

ROOT = Path(__file__).parent.parent


class FakeEngine:
    """fitness = -sum((p - 1)^2) / len(p); samples are zeros. Counts calls."""

    def __init__(self):
        self.calls = 0

    def evaluate(self, bodies, params, task, duration=None):
        self.calls += 1
        fit = [-np.mean((np.asarray(p) - 1.0) ** 2, axis=1) for p in params]
        return EngineResult(fit, [np.zeros((len(p), 6, 7)) for p in params])


def _config(**over):
    base = dict(name="t", profile="reference", task="rotation", brain_reproduction="sexual", inheritance="lamarckian",
                physics="implicit5ms_floor", engine="cpu", duration=1.0,
                evolution={"population_size": 6, "offspring_size": 3, "generations": 3},
                learning={"population_size": 4, "generations": 3})
    base.update(over)
    return experiment_from_mapping(base, "test")


def _sweep(tmp_path, configs_seeds, name="out", **kw):
    engines = {}
    for c, _ in configs_seeds:
        engines.setdefault(engine_key(c), FakeEngine())
    return Sweep(configs_seeds, tmp_path / name, progress=False, engines=engines, **kw)


def _run_and_close(tmp_path, configs_seeds, **kw) -> None:
    """A sweep run (to its stop_after, if given) and closed, as a killed one leaves its folder."""
    s = _sweep(tmp_path, configs_seeds, **kw)
    s.run()
    s.close()


def _ind(i, final, start=0.0):
    return P.Individual(i, 0, (), None, None, np.full(6762, float(i)), final_fitness=final, starting_fitness=start)


def test_tournament_and_parent_selection():
    pop = [_ind(i, f) for i, f in enumerate([0.1, 0.5, 0.5, np.nan, -1.0])]
    rng = np.random.default_rng(0)
    pairs = P.select_parents(pop, 200, rng)
    assert all(a != b for a, b in pairs)
    winners = [a for a, _ in pairs]
    assert winners.count(3) < winners.count(1)  # NaN ranks last
    # ties: the first drawn wins
    tie = [_ind(0, 1.0), _ind(1, 1.0)]

    class Draw:
        def integers(self, lo, hi, size):
            return np.array([1, 0])

    assert P.tournament(tie, Draw()) == 1


def test_survivor_selection_reference_and_clean():
    parents = [_ind(i, f) for i, f in enumerate([0.3, 0.9, 0.3, 0.1, np.nan, 0.7])]
    children = [_ind(10 + i, f) for i, f in enumerate([0.0, 5.0, -1.0])]
    ref = _config()
    got = [i.id for i in P.select_survivors(ref, parents, children)]
    # best 3 of the parents (ties: later index first) then all children, even the bad ones
    assert got == [1, 5, 2, 10, 11, 12]
    clean = _config(profile="clean")
    got = [i.id for i in P.select_survivors(clean, parents, children)]
    assert got == [11, 1, 5, 0, 2, 3]  # (mu + lambda), stable among ties, NaN and -1 dropped


def test_asexual_best_parent_by_profile():
    rng = np.random.default_rng(1)
    db = G.innovation_database()
    from mjxevo.body import develop

    g = G.initial_genome(db, 3)
    p1 = P.Individual(0, 0, (), g, develop(g), np.zeros(6762), starting_fitness=0.9, final_fitness=0.1)
    p2 = P.Individual(1, 0, (), g, develop(g), np.ones(6762), starting_fitness=0.2, final_fitness=0.8)
    for profile, expected in (("reference", 0.0), ("clean", 1.0)):
        cfg = _config(profile=profile, brain_reproduction="asexual")
        child = P.reproduce(cfg, [p1, p2], [(0, 1)], rng, db, 1, 2)[0]
        # mutation adds N(0, 0.5) to ~80% of genes: the median stays at the chosen parent's value
        assert abs(np.median(child.brain) - expected) < 0.05
        assert child.parents == (0, 1) and child.generation == 1 and child.id == 2


def test_reference_body_is_mutated_copy_of_parent1():
    db = G.innovation_database()
    from mjxevo.body import develop

    g1, g2 = G.initial_genome(db, 5), G.initial_genome(db, 6)
    pop = [P.Individual(0, 0, (), g1, develop(g1), np.zeros(6762)), P.Individual(1, 0, (), g2, develop(g2), np.zeros(6762))]
    cfg = _config()
    db2 = G.multineat.InnovationDatabase()
    db2.Deserialize(db.Serialize())  # the same innovation history for both
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    child = P.reproduce(cfg, pop, [(0, 1)], rng_a, db, 1, 2)[0]
    expected = G.mutate(G.multineat.Genome(g1), db2, G.draw_multineat_seed(rng_b))
    assert G.serialize(child.genome) == G.serialize(expected)


def test_lamarckian_writes_learned_weights_back_darwinian_does_not(tmp_path):
    for inh in ("lamarckian", "darwinian"):
        cfg = _config(inheritance=inh, name=inh)
        sweep = _sweep(tmp_path, [(cfg, 0)], name=inh)
        sweep.run()
        run = sweep.runs[0]
        for ind in run.population:
            if ind.body.num_hinges == 0 or ind.generation == 0:
                continue
            lay = brain_layout(ind.body)
            learned = extract_params(lay, ind.saved_brain)
            carried = extract_params(lay, ind.brain)
            assert ind.final_fitness == pytest.approx(-np.mean((learned - 1) ** 2), abs=1e-5)
            if inh == "lamarckian":
                np.testing.assert_array_equal(ind.brain, ind.saved_brain)
            else:
                assert not np.allclose(carried, learned)  # the unlearned genotype is carried on
                untouched = np.setdiff1d(np.arange(6762), lay.gene_indices)
                np.testing.assert_array_equal(ind.brain[untouched], ind.saved_brain[untouched])
        sweep.close()


def test_generation0_darwinian_switch(tmp_path):
    for learned0 in (True, False):
        cfg = _config(inheritance="darwinian", name=f"d{learned0}", semantics={"darwinian_learned_generation0": learned0},
                      evolution={"population_size": 6, "offspring_size": 3, "generations": 1})
        sweep = _sweep(tmp_path, [(cfg, 0)], name=f"d{learned0}")
        sweep.run()
        learners = [i for i in sweep.runs[0].population if i.body.num_hinges > 0]
        assert learners
        same = [np.array_equal(i.brain, i.saved_brain) for i in learners]
        assert all(same) if learned0 else not any(same)
        sweep.close()


def test_hingeless_robots_get_zero_fitness_and_no_learning(tmp_path):
    cfg = _config(evolution={"population_size": 8, "offspring_size": 3, "generations": 1})
    sweep = _sweep(tmp_path, [(cfg, 0)])
    sweep.run()
    pop = sweep.runs[0].population
    hingeless = [i for i in pop if i.body.num_hinges == 0]
    assert hingeless  # the seed-42 initial population has core-only bodies (SPEC §2.3)
    for i in hingeless:
        assert i.starting_fitness == 0.0 and i.final_fitness == 0.0 and len(i.learning_curve) == 0
    # FakeEngine's fitness is negative, so a core-only robot is the best: its trajectory is that of
    # the resting core (C MuJoCo), 5 Hz samples over the 1-s episode, standing where it was placed
    iid, samples = sweep.db.trajectory(sweep.runs[0].run_id, 0)
    assert iid in {i.id for i in hingeless}
    assert samples.shape == (6, 7)
    np.testing.assert_allclose(samples[:, :2], 0.0, atol=1e-6)
    assert np.all(np.abs(samples[:, 2] - samples[0, 2]) < 2e-3) and 0.0 < samples[0, 2] < 0.1
    np.testing.assert_allclose(np.linalg.norm(samples[:, 3:], axis=1), 1.0, atol=1e-9)
    sweep.close()


def test_counts_and_database(tmp_path):
    cfg = _config()
    sweep = _sweep(tmp_path, [(cfg, 0), (cfg, 1)])
    sweep.run()
    db = sweep.db
    for run in sweep.runs:
        gens = db.generations(run.run_id)
        assert [g["generation"] for g in gens] == [0, 1, 2]
        assert len(db.population(run.run_id, 2)) == 6
        assert run.next_id == 6 + 3 * 2
        learners = [i for i in db.individuals(run.run_id) if i.num_hinges > 0]
        assert all(len(i.learning_curve) == 3 for i in learners)
        assert all(np.all(np.diff(i.learning_curve) >= 0) for i in learners)  # elitist
        assert gens[1]["episodes"] == sum(1 for i in db.individuals(run.run_id, 1) if i.num_hinges > 0) * (4 + 2 * 12)
        for i in db.individuals(run.run_id):  # SPEC §8.2 on the profile's grid (reference: to_grid)
            body = develop(G.deserialize(i.body_genome), "argmin")
            expected = dataclasses.asdict(descriptors(body, "to_grid"))
            assert i.descriptors == {k: expected[k] for k in i.descriptors} and i.num_hinges == body.num_hinges
    # shared initial population: both seeds start from the same genomes, then diverge
    a, b = (db.individuals(r.run_id, 0) for r in sweep.runs)
    assert [x.body_genome for x in a] == [x.body_genome for x in b]
    assert db.dump(sweep.runs[0].run_id)["individuals"] != db.dump(sweep.runs[1].run_id)["individuals"]
    sweep.close()


def test_same_seed_same_results_and_in_process_resume(tmp_path):
    cfg = _config()
    full = _sweep(tmp_path, [(cfg, 3)], name="full")
    full.run()
    part = _sweep(tmp_path, [(cfg, 3)], name="part", stop_after=1)
    part.run()
    part.close()
    resumed = _sweep(tmp_path, [(cfg, 3)], name="part", resume=True)
    assert resumed.runs[0].generation == 0
    resumed.run()
    again = _sweep(tmp_path, [(cfg, 3)], name="again")
    again.run()
    d_full = full.db.dump(full.runs[0].run_id)
    assert resumed.db.dump(resumed.runs[0].run_id) == d_full
    assert again.db.dump(again.runs[0].run_id) == d_full
    for s in (full, resumed, again):
        s.close()


def test_learning_does_not_depend_on_batch_mates(monkeypatch):
    # learners of every run in the process share one RevDE batch, padded to the widest brain and to a
    # power-of-two robot count; a robot learns the same alone and unpadded as beside wider ones in any
    # padding (so a run in a sweep equals the run alone)
    import jax

    from mjxevo.body import develop
    from mjxevo.evolve import learning
    from mjxevo.evolve.learning import LearnJob, learn

    db, rng = G.innovation_database(), np.random.default_rng(3)
    bodies = {}
    for _ in range(40):
        g = G.random_drifted_genome(rng, db, 30)
        bodies.setdefault(brain_layout(develop(g)).num_params, g)
    bodies.pop(0, None)
    (narrow, g1), (wide, g2) = min(bodies.items()), max(bodies.items())
    assert wide > narrow
    brain = np.random.default_rng(4).normal(size=6762)

    def individuals(n_wide):
        return [P.Individual(i, 1, (), g, develop(g), brain.copy()) for i, g in enumerate([g1] + [g2] * n_wide)]

    def learn_all(inds):
        keys = [jax.random.key(11 + i) for i in range(len(inds))]
        learn([LearnJob(i, k) for i, k in zip(inds, keys)], cfg.learning, FakeEngine(), "rotation", 1.0)

    cfg = _config()
    alone, paired, crowded = individuals(0), individuals(1), individuals(learning.MIN_ROBOTS)
    with monkeypatch.context() as m:  # no padding at all: 1 robot, its own width
        m.setattr(learning, "MIN_ROBOTS", 1)
        m.setattr(learning, "MIN_WIDTH", 1)
        learn_all(alone)
    assert learning.shape_bucket(len(crowded), learning.MIN_ROBOTS) > learning.shape_bucket(2, learning.MIN_ROBOTS)
    learn_all(paired)
    learn_all(crowded)
    a = alone[0]
    assert a.final_fitness > a.starting_fitness
    for b in (paired[0], crowded[0]):
        assert (a.starting_fitness, a.final_fitness) == (b.starting_fitness, b.final_fitness)
        np.testing.assert_array_equal(a.saved_brain, b.saved_brain)
        np.testing.assert_array_equal(a.learning_curve, b.learning_curve)
    np.testing.assert_array_equal(paired[1].saved_brain, crowded[1].saved_brain)  # the wide robot too


def test_existing_output_needs_resume(tmp_path):
    cfg = _config(evolution={"population_size": 6, "offspring_size": 3, "generations": 1})
    _run_and_close(tmp_path, [(cfg, 0)])
    with pytest.raises(RuntimeError, match="--resume"):
        _sweep(tmp_path, [(cfg, 0)])


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("1,5,7-8") == [1, 5, 7, 8]
    for bad, says in (("a", "bad seed list"), ("3-1", "empty"), ("1-", "bad seed list"), ("0-3,2", "2 listed more than once"),
                      (f"{MAX_SEED + 1}", "above"), ("0-1000000000", "more than")):
        with pytest.raises(ValueError, match=f"--seeds: .*{says}"):
            parse_seeds(bad)


def test_resume_refuses_a_database_ahead_of_its_checkpoints(tmp_path):
    # a resume may drop the one generation a kill leaves between the database and the checkpoint, no more
    cfg = _config()
    _run_and_close(tmp_path, [(cfg, 0)], stop_after=2)
    import shutil

    shutil.rmtree(tmp_path / "out" / "checkpoints" / "t_seed0")
    with pytest.raises(RuntimeError, match="holds generations up to 1 of run t/seed0, but it has no checkpoint"):
        _sweep(tmp_path, [(cfg, 0)], resume=True)
    from mjxevo.store.db import ResultsDB

    with ResultsDB(tmp_path / "out" / "results.sqlite") as db:
        assert db.last_generation(db.runs()[0]["run_id"]) == 1  # nothing deleted


def test_resume_refuses_runs_the_output_was_not_started_with(tmp_path, capsys):
    cfg = _config()
    _run_and_close(tmp_path, [(cfg, 0)], stop_after=1)
    with pytest.raises(RuntimeError, match="holds run\\(s\\) t/seed0, not t/seed1"):
        _sweep(tmp_path, [(cfg, 1)], resume=True)
    # a part of a sweep, even one that has not started: the rest would fall generations behind
    _sweep(tmp_path, [(cfg, 0), (cfg, 1)], name="pair").close()
    with pytest.raises(RuntimeError, match="t/seed1 would be left behind"):
        _sweep(tmp_path, [(cfg, 0)], name="pair", resume=True)
    # and an output without checkpoints says that it starts afresh
    _sweep(tmp_path, [(cfg, 0)], name="empty", resume=True).close()
    assert "no checkpoint; starting at generation 0" in capsys.readouterr().err
    # a resume on other package versions is allowed, with a warning naming them
    import sqlite3

    with sqlite3.connect(tmp_path / "out" / "results.sqlite") as c:
        c.execute("""UPDATE runs SET versions_json = json_set(versions_json, '$.numpy', '0.0')""")
    _sweep(tmp_path, [(cfg, 0)], resume=True).close()
    err = capsys.readouterr().err
    assert f"numpy 0.0 -> {np.__version__}" in err and "resuming 1 run(s) at generation 1" in err


def test_run_names_and_seeds_are_checked():
    from mjxevo.config import ConfigError, check_seed

    for bad in ("x y", "../t", "", "-t"):
        with pytest.raises(ConfigError, match="name must be"):
            _config(name=bad)
    for bad in (-1, MAX_SEED + 1, 1.5, True):
        with pytest.raises(ValueError, match="seed must be"):
            check_seed(bad)
    assert check_seed(np.int64(MAX_SEED)) == MAX_SEED


class BatchEngine(FakeEngine):
    """FakeEngine plus a term in the number of episodes of the call: a robot's fitness depends on its
    batch mates, so a resumed sweep equals an uninterrupted one only if each generation is learned in
    the same batches."""

    def evaluate(self, bodies, params, task, duration=None):
        res = super().evaluate(bodies, params, task, duration)
        n = sum(len(p) for p in params)
        return EngineResult([f + 1e-3 * n for f in res.fitness], res.samples)


def fault_sweep(out: str, resume: bool, mixed: bool = False) -> Sweep:
    """Two runs of a sweep on BatchEngine (also run by the subprocess of the fault tests): seeds 0
    and 1 of one config, or (`mixed`) configs `a` of 2 generations and `b` of 3."""
    evolution = {"population_size": 6, "offspring_size": 3, "generations": 3}
    if mixed:
        runs = [(_config(name="a", evolution={**evolution, "generations": 2}), 0), (_config(name="b", evolution=evolution), 0)]
    else:
        cfg = _config(evolution=evolution)
        runs = [(cfg, 0), (cfg, 1)]
    return Sweep(runs, out, resume=resume, progress=False, engines={engine_key(runs[0][0]): BatchEngine()})


@pytest.mark.parametrize("fault, mixed, stored, saved", [
    ("learned:1", False, (0, 0), (0, 0)),  # mid-generation: generation 1 learned, nothing of it written
    ("written:1:0", False, (1, 0), (0, 0)),  # run 0's generation 1 in the database, not in its checkpoint
    ("checkpointed:1:0", False, (1, 0), (1, 0)),  # run 0 a generation ahead of run 1
    ("checkpointed:1:0", True, (1, 0), (1, 0)),  # run 0 finished (its last generation), run 1 not: rolled back too
])
def test_sweep_killed_at_a_fault_point_resumes_to_identical_results(tmp_path, fault, mixed, stored, saved):
    from mjxevo.evolve.run import FAULT_EXIT
    from mjxevo.store.db import ResultsDB

    ref = fault_sweep(str(tmp_path / "ref"), False, mixed)
    ref.run()
    out = tmp_path / "killed"
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import test_evolution as T; "
              f"T.fault_sweep(sys.argv[1], False, {mixed}).run()")
    res = subprocess.run([sys.executable, "-c", script, str(out)], env={**os.environ, "MJXEVO_FAULT": fault}, capture_output=True, text=True)
    assert res.returncode == FAULT_EXIT, res.stderr[-2000:]
    assert f"MJXEVO_FAULT={fault}" in res.stderr
    with ResultsDB(out / "results.sqlite") as db:
        assert tuple(db.last_generation(r["run_id"]) for r in db.runs()) == stored
    folders = ("a_seed0", "b_seed0") if mixed else ("t_seed0", "t_seed1")
    steps = tuple(max(int(p.name) for p in (out / "checkpoints" / f).iterdir() if p.name.isdigit()) for f in folders)
    assert steps == saved
    resumed = fault_sweep(str(out), True, mixed)
    assert [r.generation for r in resumed.runs] == [min(saved)] * 2  # run 0 rolled back beside run 1
    resumed.run()
    dumps = [ref.db.dump(r.run_id) for r in ref.runs]
    assert [resumed.db.dump(r.run_id) for r in resumed.runs] == dumps
    resumed.close()
    ref.close()
    again = fault_sweep(str(tmp_path / "ref"), True, mixed)  # a finished sweep resumes to nothing
    assert all(r.done for r in again.runs)
    again.run()
    assert [again.db.dump(r.run_id) for r in again.runs] == dumps
    again.close()


def test_resume_refuses_checkpoints_of_another_run_and_runs_out_of_step(tmp_path):
    from mjxevo.store.db import ResultsDB

    cfg = _config()
    _run_and_close(tmp_path, [(cfg, 0), (cfg, 1)], stop_after=1)
    ck = tmp_path / "out" / "checkpoints"
    (ck / "t_seed0").rename(ck / "swap")
    (ck / "t_seed1").rename(ck / "t_seed0")
    (ck / "swap").rename(ck / "t_seed1")
    with pytest.raises(RuntimeError, match="checkpoint 0 belongs to another run \\(run 't/seed1', expected 't/seed0'\\)"):
        _sweep(tmp_path, [(cfg, 0), (cfg, 1)], resume=True)
    # runs two generations apart (no kill leaves that): refused, nothing deleted
    s = _sweep(tmp_path, [(cfg, 0), (cfg, 1)], name="apart", stop_after=1)
    s.run()
    s.runs, s.stop_after = s.runs[:1], 2  # then seed 0 alone, to generation 2
    s.run()
    s.close()
    with pytest.raises(RuntimeError, match="t/seed0 are more than one generation ahead"):
        _sweep(tmp_path, [(cfg, 0), (cfg, 1)], name="apart", resume=True)
    with ResultsDB(tmp_path / "apart" / "results.sqlite") as db:
        assert [db.last_generation(r["run_id"]) for r in db.runs()] == [2, 0]


def _damage(step_dir: Path, part: str) -> None:
    """Empty the files of a checkpoint that a power loss may leave without their data."""
    files = [f for f in step_dir.rglob("*") if f.is_file() and (part == "all" or str(f.relative_to(step_dir)).startswith(part))]
    assert files
    for f in files:
        f.write_bytes(b"")


@pytest.mark.parametrize("part", ["meta", "arrays/ocdbt.process_0/d", "all"])
def test_damaged_newest_checkpoint_resumes_from_the_one_before(tmp_path, capsys, part):
    # the database holds generation 1 of both runs, and run 0's checkpoint 1 is damaged: run 0 restores
    # checkpoint 0, run 1 is rolled back to its checkpoint 0 beside it, and both end as uninterrupted
    cfg = _config()
    ref = _sweep(tmp_path, [(cfg, 0), (cfg, 1)], name="ref")
    ref.run()
    _run_and_close(tmp_path, [(cfg, 0), (cfg, 1)], stop_after=2)
    ck = tmp_path / "out" / "checkpoints"
    _damage(ck / "t_seed0" / "1", part)
    capsys.readouterr()
    resumed = _sweep(tmp_path, [(cfg, 0), (cfg, 1)], resume=True)
    err = capsys.readouterr().err
    assert "checkpoint 1 of run t/seed0 cannot be read" in err and "resuming from checkpoint 0" in err
    assert f"moved to {ck / 't_seed0.damaged' / '1'}" in err and (ck / "t_seed0.damaged" / "1").is_dir()
    assert [r.generation for r in resumed.runs] == [0, 0]
    for run in ("t_seed0", "t_seed1"):
        assert sorted(p.name for p in (ck / run).iterdir() if p.name.isdigit()) == ["0"]
    resumed.run()
    assert [resumed.db.dump(r.run_id) for r in resumed.runs] == [ref.db.dump(r.run_id) for r in ref.runs]
    resumed.close()
    ref.close()


def test_damaged_first_checkpoint_restarts_the_run(tmp_path, capsys):
    cfg = _config()
    ref = _sweep(tmp_path, [(cfg, 0)], name="ref")
    ref.run()
    _run_and_close(tmp_path, [(cfg, 0)], stop_after=1)  # generation 0 in the database and its checkpoint
    _damage(tmp_path / "out" / "checkpoints" / "t_seed0" / "0", "meta")
    capsys.readouterr()
    resumed = _sweep(tmp_path, [(cfg, 0)], resume=True)
    err = capsys.readouterr().err
    assert "checkpoint 0 of run t/seed0 cannot be read" in err and "resuming from the start" in err
    assert "found no readable checkpoint; starting at generation 0" in err
    assert resumed.db.last_generation(resumed.runs[0].run_id) is None
    resumed.run()
    assert resumed.db.dump(resumed.runs[0].run_id) == ref.db.dump(ref.runs[0].run_id)
    resumed.close()
    ref.close()


def test_resume_refuses_unreadable_checkpoints_a_kill_cannot_explain(tmp_path):
    from mjxevo.store.db import ResultsDB

    cfg = _config()
    _run_and_close(tmp_path, [(cfg, 0), (cfg, 1)], stop_after=2)
    ck = tmp_path / "out" / "checkpoints"

    def unchanged():
        with ResultsDB(tmp_path / "out" / "results.sqlite") as db:
            assert [db.last_generation(r["run_id"]) for r in db.runs()] == [1, 1]  # nothing deleted
        assert sorted(p.name for p in ck.iterdir()) == ["t_seed0", "t_seed1"]  # nothing moved
        for run in ("t_seed0", "t_seed1"):
            assert sorted(p.name for p in (ck / run).iterdir() if p.name.isdigit()) == ["0", "1"]

    _damage(ck / "t_seed1" / "0", "meta")  # run 0 falls back to 0, so run 1 needs its unreadable 0
    _damage(ck / "t_seed0" / "1", "meta")
    with pytest.raises(RuntimeError, match="need generation 0 of t/seed1, whose checkpoint cannot be read .*nothing was resumed or deleted"):
        _sweep(tmp_path, [(cfg, 0), (cfg, 1)], resume=True)
    unchanged()
    _damage(ck / "t_seed0" / "0", "meta")  # the database 2 generations ahead of any readable checkpoint
    with pytest.raises(RuntimeError, match="holds generations up to 1 of run t/seed0, but it has no readable checkpoint in "
                       ".*checkpoint 1 cannot be read .*checkpoint 0 cannot be read .*nothing was resumed or deleted"):
        _sweep(tmp_path, [(cfg, 0), (cfg, 1)], resume=True)
    unchanged()


def test_each_checkpoint_is_flushed_to_disk_before_the_next_generation(tmp_path, monkeypatch):
    from mjxevo.evolve import run as R

    events = []
    monkeypatch.setattr(R, "fsync_tree", lambda p: events.append(("fsync", Path(p).name, (Path(p) / "commit_success.txt").exists())))
    s = _sweep(tmp_path, [(_config(), 0)])
    write = s.db.write_generation
    monkeypatch.setattr(s.db, "write_generation", lambda *a: (events.append(("db", a[1].generation)), write(*a)))
    s.run()
    s.close()
    assert events == [("db", 0), ("fsync", "0", True), ("db", 1), ("fsync", "1", True), ("db", 2), ("fsync", "2", True)]


def _mjxevo(*args):
    return [sys.executable, "-m", "mjxevo", *args]


def test_killed_run_resumes_to_identical_results(tmp_path):
    """The real smoke pipeline on CPU MuJoCo, 3 generations: SIGKILL during generation 1 or 2, resume,
    and compare every table with an uninterrupted run."""
    cfg = tmp_path / "smoke3.yaml"
    cfg.write_text((ROOT / "configs" / "smoke.yaml").read_text().replace("generations: 2", "generations: 3"))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ref = tmp_path / "ref"
    subprocess.run(_mjxevo("run", str(cfg), "--seed", "5", "--out", str(ref), "--quiet"), check=True, env=env, capture_output=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen(_mjxevo("run", str(cfg), "--seed", "5", "--out", str(out), "--quiet"), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = out / "checkpoints" / "smoke_seed5"
    deadline = time.time() + 120
    while time.time() < deadline and not (ck.exists() and any(p.name == "0" for p in ck.iterdir())):
        time.sleep(0.05)
    time.sleep(0.5)  # into generation 1
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode != 0, "the run finished before it could be killed"
    from mjxevo.store.db import ResultsDB

    with ResultsDB(out / "results.sqlite") as db:  # killed with generation 1 or 2 still to do
        assert db.last_generation(db.runs()[0]["run_id"]) in (0, 1)
    res = subprocess.run(_mjxevo("run", str(cfg), "--seed", "5", "--out", str(out), "--quiet"), env=env, capture_output=True, text=True)
    assert res.returncode == 2 and "--resume" in res.stderr
    subprocess.run(_mjxevo("run", str(cfg), "--seed", "5", "--out", str(out), "--resume", "--quiet"), check=True, env=env, capture_output=True)
    with ResultsDB(ref / "results.sqlite") as a, ResultsDB(out / "results.sqlite") as b:
        ra, rb = a.runs()[0]["run_id"], b.runs()[0]["run_id"]
        assert a.dump(ra) == b.dump(rb)
        assert a.last_generation(ra) == 2
