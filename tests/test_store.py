"""Results database: round trips, atomicity, resume support, errors, dumps."""

from __future__ import annotations

import dataclasses
import math
import sqlite3
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjxevo.store import db as store
from mjxevo.store import (
    BRAIN_SIZE,
    DESCRIPTOR_KEYS,
    GenerationRecord,
    IndividualRecord,
    ResultsDB,
    ResultsDBError,
    decode_array,
    encode_array,
)

CONFIG = {"task": "rotation", "reproduction": "sexual", "inheritance": "lamarckian", "physics": {"timestep": 0.005}}
VERSIONS = {"mjxevo": "0.1.0", "jax": "0.4.30", "mujoco": "3.2.0", "multineat": "0.12", "numpy": "1.26", "python": "3.11"}
NAME = "rotation-sexual-lamarckian-reference/seed3"

# A genome text with the awkward characters a serialization may hold.
GENOME = "MultiNEAT genome 1\n\tneurons: 7 \u00e9 'q' \"dq\" ; -- DROP TABLE runs;\n\x00tail\r\n"


def _individual(iid: int, gen: int, parents: tuple[int, ...] = (), *, rng: np.random.Generator | None = None,
                final: float | None = None, learned: bool = True, brain_size: int = BRAIN_SIZE) -> IndividualRecord:
    rng = rng or np.random.default_rng(iid)
    return IndividualRecord(
        individual_id=iid,
        generation_born=gen,
        parents=parents,
        body_genome=f"{GENOME}#{iid}",
        brain_genotype=rng.normal(size=brain_size),
        starting_fitness=float(rng.normal()),
        final_fitness=float(rng.normal()) if final is None else final,
        num_hinges=int(rng.integers(0, 10)),
        descriptors=dict(
            absolute_size=int(rng.integers(1, 20)),
            proportion=float(rng.random()),
            num_bricks=int(rng.integers(0, 10)),
            rel_num_limbs=float(rng.random()),
            symmetry=float(rng.random()),
            branching=float(rng.random()),
            coverage=float(rng.random()),
        ),
        learning_curve=np.sort(rng.normal(size=10)) if learned else np.zeros(0),
    )


def _generation(gen: int, new: list[IndividualRecord], population: list[int], *, trajectory: bool = True,
                wall_s: float = 1.5) -> GenerationRecord:
    finals = [i.final_fitness for i in new] or [0.0]
    best = new[0].individual_id if new else population[0]
    return GenerationRecord(
        generation=gen,
        new_individuals=tuple(new),
        population=tuple(population),
        best_final_fitness=float(np.max(finals)),
        mean_final_fitness=float(np.mean(finals)),
        wall_s=wall_s,
        episodes=11 * len(new),
        nonfinite=0,
        best_trajectory=(best, np.random.default_rng(gen).normal(size=(3 * gen + 2, 7))) if trajectory else None,
    )


def _write_run(db: ResultsDB, run: int, generations: int = 3, pop: int = 4, *, wall_s: float = 1.5) -> None:
    """gen 0: ids 0..pop-1; gen g adds pop children of the previous population; survivors = ids in
    descending order (deterministic)."""
    population = list(range(pop))
    db.write_generation(run, _generation(0, [_individual(i, 0, brain_size=8) for i in population], population,
                                         wall_s=wall_s))
    next_id = pop
    for g in range(1, generations):
        children = [
            _individual(next_id + k, g, (population[k], population[(k + 1) % pop]), brain_size=8)
            for k in range(pop)
        ]
        next_id += pop
        population = sorted(population + [c.individual_id for c in children], reverse=True)[:pop]
        db.write_generation(run, _generation(g, children, population, wall_s=wall_s))


def _assert_same_individual(a: IndividualRecord, b: IndividualRecord) -> None:
    assert a.individual_id == b.individual_id and a.generation_born == b.generation_born
    assert a.parents == b.parents
    assert a.body_genome == b.body_genome
    assert a.brain_genotype.dtype == np.float64
    assert encode_array(a.brain_genotype) == encode_array(b.brain_genotype)
    for x, y in [(a.starting_fitness, b.starting_fitness), (a.final_fitness, b.final_fitness)]:
        assert struct.pack("<d", x) == struct.pack("<d", y) or (math.isnan(x) and math.isnan(y))
    assert a.num_hinges == b.num_hinges
    assert set(a.descriptors) == set(DESCRIPTOR_KEYS)
    for k in DESCRIPTOR_KEYS:
        assert a.descriptors[k] == b.descriptors[k] or (math.isnan(a.descriptors[k]) and math.isnan(b.descriptors[k]))
    np.testing.assert_array_equal(a.learning_curve, b.learning_curve)


@pytest.fixture
def db(tmp_path):
    with ResultsDB(tmp_path / "results.sqlite") as d:
        yield d


# ------------------------------------------------------------------------------------------ round trips


def test_array_helpers_exact():
    values = np.array([0.1, -0.0, np.inf, -np.inf, 5e-324, 1.7976931348623157e308, np.nan])
    blob = encode_array(values)
    assert blob == values.astype("<f8").tobytes() and len(blob) == 8 * len(values)
    back = decode_array(blob)
    assert back.tobytes() == values.tobytes() and back.flags.writeable
    assert decode_array(encode_array(np.arange(14.0).reshape(2, 7)), (2, 7)).shape == (2, 7)
    big_endian = np.arange(3.0, dtype=">f8")
    assert encode_array(big_endian) == np.arange(3.0).astype("<f8").tobytes()
    with pytest.raises(ValueError):
        decode_array(b"123")


def test_every_field_round_trips(db, tmp_path):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    brain = np.random.default_rng(0).normal(size=BRAIN_SIZE)
    brain[:4] = [np.nan, np.inf, -np.inf, -0.0]
    founders = [_individual(i, 0) for i in range(3)]
    founders[0] = dataclasses.replace(founders[0], brain_genotype=brain)
    founders[1] = dataclasses.replace(founders[1], final_fitness=math.inf, starting_fitness=-math.inf)
    founders[2] = dataclasses.replace(
        founders[2], final_fitness=math.nan, starting_fitness=math.nan, learning_curve=np.zeros(0),
        descriptors={**founders[2].descriptors, "symmetry": math.nan, "coverage": math.inf},
    )
    samples = np.random.default_rng(1).normal(size=(151, 7))
    samples[0, 0] = np.nan
    g0 = GenerationRecord(0, tuple(founders), (2, 0, 1), math.inf, math.nan, 12.25, 33, 2, (1, samples))
    db.write_generation(run, g0)
    child = _individual(3, 1, (1, 0))
    child = dataclasses.replace(child, learning_curve=np.array([-np.inf, np.nan, *np.arange(8.0)]))
    asexual = _individual(4, 1, (2,))
    db.write_generation(run, _generation(1, [child, asexual], [3, 1, 4], trajectory=False))

    for original in [*founders, child, asexual]:
        _assert_same_individual(db.individual(run, original.individual_id), original)
    back0 = db.individual(run, 0)
    assert back0.brain_genotype.tobytes() == brain.astype("<f8").tobytes()  # NaN payload and -0.0 too
    assert back0.brain_genotype.shape == (BRAIN_SIZE,)
    assert db.individual(run, 1).final_fitness == math.inf and db.individual(run, 1).starting_fitness == -math.inf
    assert math.isnan(db.individual(run, 2).final_fitness)
    assert db.individual(run, 2).learning_curve.shape == (0,)
    assert db.individual(run, 4).parents == (2,) and db.individual(run, 3).parents == (1, 0)
    assert isinstance(db.individual(run, 3).descriptors["absolute_size"], int)

    assert db.population(run, 0) == [2, 0, 1] and db.population(run, 1) == [3, 1, 4]
    rows = db.generations(run)
    assert [r["generation"] for r in rows] == [0, 1]
    assert rows[0]["best_final_fitness"] == math.inf and math.isnan(rows[0]["mean_final_fitness"])
    assert (rows[0]["wall_s"], rows[0]["episodes"], rows[0]["nonfinite"], rows[0]["run_id"]) == (12.25, 33, 2, run)
    iid, back_samples = db.trajectory(run, 0)
    assert iid == 1 and back_samples.shape == (151, 7) and back_samples.tobytes() == samples.tobytes()
    assert db.trajectory(run, 1) is None
    assert db.last_generation(run) == 1
    assert [i.individual_id for i in db.individuals(run, 1)] == [3, 4]

    # Persisted: a fresh connection reads the same, and the storage really is as documented.
    db.close()
    with ResultsDB(tmp_path / "results.sqlite") as again:
        _assert_same_individual(again.individual(run, 1), founders[1])
        assert again.population(run, 1) == [3, 1, 4]
    raw = sqlite3.connect(tmp_path / "results.sqlite")
    assert raw.execute("SELECT final_fitness FROM individuals WHERE individual_id = 2").fetchone() == (None,)
    assert raw.execute("SELECT final_fitness FROM individuals WHERE individual_id = 1").fetchone() == (math.inf,)
    assert raw.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == (str(store.SCHEMA_VERSION),)
    raw.close()


def test_negative_zero_reads_back_equal(db):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    db.write_generation(run, _generation(0, [_individual(0, 0, final=-0.0, brain_size=2)], [0]))
    assert db.individual(run, 0).final_fitness == 0.0  # documented: the sign of zero is not kept


# ------------------------------------------------------------------------------------------ atomicity


def _visible(db: ResultsDB, run: int, gen: int) -> dict[str, int]:
    c = sqlite3.connect(db.path)
    counts = {
        table: c.execute(f"SELECT COUNT(*) FROM {table} WHERE run_id = ? AND {col} = ?", (run, gen)).fetchone()[0]
        for table, col in [("generations", "generation"), ("individuals", "generation_born"),
                           ("population", "generation"), ("trajectories", "generation")]
    }
    counts["parents"] = c.execute("SELECT COUNT(*) FROM parents WHERE child_id >= 10").fetchone()[0]
    counts["learning_curves"] = c.execute("SELECT COUNT(*) FROM learning_curves WHERE individual_id >= 10").fetchone()[0]
    c.close()
    return counts


def test_failure_midway_leaves_nothing(db, monkeypatch):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    db.write_generation(run, _generation(0, [_individual(i, 0, brain_size=4) for i in range(2)], [0, 1]))
    record = _generation(1, [_individual(10, 1, (0, 1), brain_size=4), _individual(11, 1, (1,), brain_size=4)],
                         [10, 11])

    # 1. The process dies (an exception) after the generation row, individuals, parents and curves are in.
    def boom(*args, **kwargs):
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(db, "_insert_population", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        db.write_generation(run, record)
    assert set(_visible(db, run, 1).values()) == {0}
    assert db.last_generation(run) == 0
    monkeypatch.undo()

    # 2. The database itself refuses the second part: the population names an unknown individual.
    bad = dataclasses.replace(record, population=(10, 99))
    with pytest.raises(ResultsDBError, match="generation 1"):
        db.write_generation(run, bad)
    assert set(_visible(db, run, 1).values()) == {0}

    # 3. A record whose second individual is malformed (its parent does not exist).
    bad = dataclasses.replace(record, new_individuals=(record.new_individuals[0], _individual(11, 1, (77,))))
    with pytest.raises(ResultsDBError):
        db.write_generation(run, bad)
    assert set(_visible(db, run, 1).values()) == {0}

    # The database still works, and the good record goes in whole.
    db.write_generation(run, record)
    assert db.last_generation(run) == 1 and db.population(run, 1) == [10, 11]
    assert _visible(db, run, 1) == dict(generations=1, individuals=2, population=2, trajectories=1, parents=3,
                                        learning_curves=20)


_CRASH_SCRIPT = """
import os, sys
sys.path.insert(0, {tests!r})
from test_store import CONFIG, NAME, VERSIONS, _generation, _individual
from mjxevo.store import ResultsDB
db = ResultsDB({path!r})
run = db.run_id(NAME, 3, CONFIG, VERSIONS)
db.write_generation(run, _generation(0, [_individual(0, 0, brain_size=4)], [0]))
def die(*args):
    os._exit(3)  # no cleanup, no rollback: like a kill -9 in the middle of the generation
db._insert_trajectory = die
db.write_generation(run, _generation(1, [_individual(10, 1, (0,), brain_size=4)], [10]))
"""


def test_process_killed_midway_leaves_nothing(tmp_path):
    path = tmp_path / "crash.sqlite"
    script = _CRASH_SCRIPT.format(tests=str(Path(__file__).parent), path=str(path))
    assert subprocess.run([sys.executable, "-c", script], timeout=60).returncode == 3
    with ResultsDB(path) as db:
        run = db.run_id(NAME, 3, CONFIG, VERSIONS)
        assert db.last_generation(run) == 0 and [i.individual_id for i in db.individuals(run)] == [0]
        assert set(_visible(db, run, 1).values()) == {0}
        db.write_generation(run, _generation(1, [_individual(10, 1, (0,), brain_size=4)], [10]))
        assert db.population(run, 1) == [10]


def test_duplicate_generation_rejected(db):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    record = _generation(0, [_individual(0, 0, brain_size=2)], [0])
    db.write_generation(run, record)
    with pytest.raises(ValueError, match="already written"):
        db.write_generation(run, record)
    other = _generation(0, [_individual(5, 0, brain_size=2)], [5])
    with pytest.raises(ValueError, match="already written"):
        db.write_generation(run, other)
    with pytest.raises(ValueError):  # an individual id reused in a later generation
        db.write_generation(run, _generation(1, [_individual(0, 1, (0,), brain_size=2)], [0]))
    assert len(db.individuals(run)) == 1 and db.last_generation(run) == 0


def test_record_validation(db):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    ind = _individual(0, 0, brain_size=2)
    for bad in [
        dataclasses.replace(ind, generation_born=1),
        dataclasses.replace(ind, descriptors={k: 1.0 for k in DESCRIPTOR_KEYS[:-1]}),
        dataclasses.replace(ind, descriptors={**ind.descriptors, "num_bricks": 2.5}),
        dataclasses.replace(ind, brain_genotype=np.zeros((2, 2))),
    ]:
        with pytest.raises(ValueError):
            db.write_generation(run, _generation(0, [bad], [0]))
    with pytest.raises(ValueError, match="trajectory"):
        db.write_generation(run, dataclasses.replace(_generation(0, [ind], [0]), best_trajectory=(0, np.zeros((3, 6)))))
    with pytest.raises(KeyError):
        db.write_generation(run + 1, _generation(0, [ind], [0]))
    assert db.last_generation(run) is None


# ------------------------------------------------------------------------------------------ resume


def test_delete_generations_after(db):
    run = db.run_id(NAME, 3, CONFIG, VERSIONS)
    other = db.run_id(NAME, 4, CONFIG, VERSIONS)
    _write_run(db, run, generations=4)
    _write_run(db, other, generations=4)
    before_other = db.dump(other)
    full = db.dump(run)

    db.delete_generations_after(run, 1)
    assert db.last_generation(run) == 1
    assert [g["generation"] for g in db.generations(run)] == [0, 1]
    assert {i.generation_born for i in db.individuals(run)} == {0, 1}
    with pytest.raises(KeyError):
        db.population(run, 2)
    assert db.trajectory(run, 2) is None
    c = sqlite3.connect(db.path)
    assert c.execute("SELECT COUNT(*) FROM parents WHERE run_id = ? AND child_id >= 8", (run,)).fetchone() == (0,)
    assert c.execute("SELECT COUNT(*) FROM learning_curves WHERE run_id = ? AND individual_id >= 8",
                     (run,)).fetchone() == (0,)
    assert c.execute("PRAGMA foreign_key_check").fetchall() == []
    c.close()
    assert db.dump(other) == before_other  # other runs untouched

    # Rewriting the dropped generations reproduces the uninterrupted run.
    db.delete_generations_after(run, -1)
    assert db.last_generation(run) is None and db.individuals(run) == []
    _write_run(db, run, generations=4, wall_s=99.0)
    assert db.dump(run) == full


def test_last_generation_none(db):
    assert db.last_generation(db.run_id(NAME, 3, CONFIG, VERSIONS)) is None


# ------------------------------------------------------------------------------------------ runs


def test_run_id_get_or_create_and_mismatch(db):
    a = db.run_id(NAME, 3, CONFIG, VERSIONS)
    assert db.run_id(NAME, 3, dict(reversed(list(CONFIG.items()))), VERSIONS) == a  # key order is irrelevant
    assert db.run_id(NAME, 3, CONFIG, {**VERSIONS, "jax": "9"}) == a  # versions do not identify a run
    b = db.run_id(NAME, 4, CONFIG, VERSIONS)
    c = db.run_id("navigation/seed3", 3, CONFIG, VERSIONS)
    assert len({a, b, c}) == 3
    changed = {**CONFIG, "task": "navigation", "physics": {"timestep": 0.002}, "extra": 1}
    with pytest.raises(ValueError) as err:
        db.run_id(NAME, 3, changed, VERSIONS)
    message = str(err.value)
    assert NAME in message and "seed 3" in message
    for key in ("task", "physics.timestep", "extra"):
        assert key in message
    assert "reproduction" not in message
    runs = db.runs()
    assert [r["run_id"] for r in runs] == [a, b, c] and runs[0]["config"] == CONFIG
    assert runs[0]["versions"] == VERSIONS


# ------------------------------------------------------------------------------------------ opening


def test_open_errors_name_the_file(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("this is not a database\n" * 100)
    with pytest.raises(ResultsDBError, match="notes.txt"):
        ResultsDB(text)
    assert text.read_text().startswith("this is not")

    foreign = tmp_path / "other.sqlite"
    c = sqlite3.connect(foreign)
    c.execute("CREATE TABLE stuff (x)")
    c.commit()
    c.close()
    with pytest.raises(ResultsDBError, match="other.sqlite.*not an mjxevo"):
        ResultsDB(foreign)

    wrong_meta = tmp_path / "meta.sqlite"
    c = sqlite3.connect(wrong_meta)
    c.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
    c.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    c.commit()
    c.close()
    with pytest.raises(ResultsDBError, match="meta.sqlite.*not an mjxevo"):
        ResultsDB(wrong_meta)

    old = tmp_path / "old.sqlite"
    ResultsDB(old).close()
    c = sqlite3.connect(old)
    c.execute("UPDATE meta SET value = '0' WHERE key = 'schema_version'")
    c.commit()
    c.close()
    with pytest.raises(ResultsDBError, match="old.sqlite.*version 0"):
        ResultsDB(old)

    with pytest.raises(ResultsDBError, match="adir"):
        (tmp_path / "adir").mkdir()
        ResultsDB(tmp_path / "adir")


def test_empty_and_nested_paths_create_a_db(tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    with ResultsDB(empty) as d:
        assert d.runs() == []
    with ResultsDB(tmp_path / "a" / "b" / "sweep.sqlite") as d:
        d.run_id(NAME, 0, CONFIG, VERSIONS)
    with ResultsDB(tmp_path / "a" / "b" / "sweep.sqlite") as d:  # reopen: existing schema accepted
        assert len(d.runs()) == 1


# ------------------------------------------------------------------------------------------ dumps


def test_dump_equality(tmp_path):
    with ResultsDB(tmp_path / "one.sqlite") as one, ResultsDB(tmp_path / "two.sqlite") as two:
        ra = one.run_id(NAME, 3, CONFIG, VERSIONS)
        two.run_id("unrelated", 0, {}, {})  # run ids differ between the files
        rb = two.run_id(NAME, 3, CONFIG, VERSIONS)
        assert ra != rb
        _write_run(one, ra, wall_s=1.0)
        _write_run(two, rb, wall_s=2.0)  # wall-clock differs: ignored
        nan_record = _generation(3, [_individual(100, 3, (0,), final=math.nan, brain_size=8)], [100])
        one.write_generation(ra, nan_record)
        two.write_generation(rb, nan_record)
        dump = one.dump(ra)
        assert dump == two.dump(rb)
        assert dump["run"]["name"] == NAME and len(dump["individuals"]) == 13
        assert dump["population"][3] == [100]
        assert "wall_s" not in dump["generations"][0] and "created" not in dump["run"]

        # One value differs -> unequal.
        three = ResultsDB(tmp_path / "three.sqlite")
        rc = three.run_id(NAME, 3, CONFIG, VERSIONS)
        _write_run(three, rc)
        three.write_generation(rc, dataclasses.replace(
            nan_record, new_individuals=(dataclasses.replace(nan_record.new_individuals[0], final_fitness=0.5),)))
        assert three.dump(rc) != dump
        three.close()

        four = ResultsDB(tmp_path / "four.sqlite")
        rd = four.run_id(NAME, 3, CONFIG, VERSIONS)
        _write_run(four, rd)
        brain = nan_record.new_individuals[0].brain_genotype.copy()
        brain[3] = np.nextafter(brain[3], np.inf)  # one ulp in one brain weight
        four.write_generation(rd, dataclasses.replace(
            nan_record, new_individuals=(dataclasses.replace(nan_record.new_individuals[0], brain_genotype=brain),)))
        assert four.dump(rd) != dump
        four.close()


def test_dump_unknown_run(db):
    with pytest.raises(KeyError):
        db.dump(12)
    with pytest.raises(KeyError):
        db.individual(db.run_id(NAME, 3, CONFIG, VERSIONS), 0)


def test_atomic_write_replaces_whole_or_not_at_all(tmp_path, monkeypatch):
    import os

    from mjxevo.store.files import _umask, atomic_write

    path = tmp_path / "genome.txt"
    atomic_write(path, b"new")
    assert path.read_text() == "new"
    assert (path.stat().st_mode & 0o777) == 0o666 & ~_umask()  # as a plain open() would make it
    os.chmod(path, 0o640)
    atomic_write(path, "newer")
    assert path.read_text() == "newer" and (path.stat().st_mode & 0o777) == 0o640  # a replaced file keeps its mode

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk gone"):
        atomic_write(path, "half")
    assert path.read_text() == "newer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["genome.txt"]  # no temp file left


def test_fsync_tree_flushes_every_file_and_folder(tmp_path, monkeypatch):
    import os

    from mjxevo.store.files import fsync_tree

    tree = tmp_path / "ck" / "3"
    (tree / "arrays" / "d").mkdir(parents=True)
    for p in ("commit_success.txt", "arrays/manifest", "arrays/d/0f6f"):
        (tree / p).write_text(p)
    flushed, fsync = set(), os.fsync

    def recording(fd):
        flushed.add(os.fstat(fd).st_ino)
        fsync(fd)

    monkeypatch.setattr(os, "fsync", recording)
    fsync_tree(tree)
    expected = {p.stat().st_ino for p in [tree, tree.parent, *tree.rglob("*")]}
    assert flushed == expected  # the folder holding the tree too: the rename that put it there
