"""The results database: one SQLite file per run or per sweep (stdlib `sqlite3`, no ORM).

The schema, column by column, with example queries, is in docs/results_schema.md.

Durability rules:

* WAL journal mode, `PRAGMA foreign_keys=ON`, a busy timeout so that several processes of one sweep may
  share a file.
* The connection runs in autocommit mode and every write is one explicit `BEGIN IMMEDIATE ... COMMIT`
  transaction (one per generation, one per `run_id` creation, one per `delete_generations_after`), so a
  crash or an exception never leaves part of a generation visible.

Non-finite reals: SQLite's REAL holds +inf and -inf exactly (Python's sqlite3 binds them as IEEE
doubles), but it turns NaN into NULL. So every REAL value column is nullable and NULL *means NaN*; the
API writes NaN as NULL and reads NULL back as `float("nan")`. ±inf and every finite double round-trip
bit-exactly, except that -0.0 reads back as 0.0 (SQLite stores integral reals as integers; the two compare
equal). Arrays (brain genotypes, trajectories) are BLOBs of float64 little-endian bytes and round-trip
bit-exactly, NaN payloads and -0.0 included.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA_VERSION = 1
APPLICATION = "mjxevo-results"
BRAIN_SIZE = 6762  # values in a brain genotype (documented; not enforced, so tests may use small ones)
TRAJECTORY_COLUMNS = 7  # x, y, z, qw, qx, qy, qz
DESCRIPTOR_KEYS = (
    "absolute_size",
    "proportion",
    "num_bricks",
    "rel_num_limbs",
    "symmetry",
    "branching",
    "coverage",
)
_INTEGER_DESCRIPTORS = frozenset({"absolute_size", "num_bricks"})
BUSY_TIMEOUT_S = 120.0
RESULTS_FILE = "results.sqlite"  # its name in a run's or sweep's output folder


class ResultsDBError(ValueError):
    """The file is not an mjxevo results database, has another schema version, or the content asked to
    be written contradicts what is stored. The message names the file."""


# --------------------------------------------------------------------------------------------- records


@dataclasses.dataclass(frozen=True)
class IndividualRecord:
    """One robot, written once, in the generation it was born."""

    individual_id: int  # unique within a run
    generation_born: int
    parents: tuple[int, ...]  # () for generation 0, else (first, second tournament winner)
    body_genome: str  # MultiNEAT serialization of the CPPN
    brain_genotype: np.ndarray  # (BRAIN_SIZE,) float64 — the learned weights (SPEC §6), in every variant
    starting_fitness: float
    final_fitness: float
    num_hinges: int
    descriptors: dict[str, float]  # the keys of DESCRIPTOR_KEYS
    learning_curve: np.ndarray  # (10,) best fitness per RevDE iteration; (0,) if it did not learn


@dataclasses.dataclass(frozen=True)
class GenerationRecord:
    """Everything one generation adds to a run."""

    generation: int
    new_individuals: tuple[IndividualRecord, ...]
    population: tuple[int, ...]  # individual ids, in population-list order (rank 0..)
    best_final_fitness: float
    mean_final_fitness: float
    wall_s: float
    episodes: int
    nonfinite: int  # non-finite episodes counted in this generation
    best_trajectory: tuple[int, np.ndarray] | None  # (individual_id, samples (S, 7)) at 5 Hz


# --------------------------------------------------------------------------------------------- helpers


def encode_array(values: np.ndarray | Sequence[float]) -> bytes:
    """float64 little-endian bytes of `values` (C order); the inverse of `decode_array`."""
    return np.ascontiguousarray(np.asarray(values, dtype="<f8")).tobytes()


def decode_array(blob: bytes, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A writable native float64 array from `encode_array`'s bytes, reshaped to `shape` if given."""
    if len(blob) % 8:
        raise ValueError(f"blob of {len(blob)} bytes is not a whole number of float64 values")
    array = np.frombuffer(blob, dtype="<f8").astype(np.float64)
    return array.reshape(shape) if shape is not None else array


def _real(value: float) -> float | None:
    """A REAL column's value: NaN -> NULL (SQLite would do it anyway), ±inf and finite as themselves."""
    value = float(value)
    return None if math.isnan(value) else value


def _unreal(value: float | int | None) -> float:
    return math.nan if value is None else float(value)


def _descriptors(values: Sequence[Any]) -> dict[str, float]:
    """The descriptor columns of a row, in DESCRIPTOR_KEYS order, as stored (NULL reads as NaN)."""
    return {k: (int(v) if k in _INTEGER_DESCRIPTORS else _unreal(v)) for k, v in zip(DESCRIPTOR_KEYS, values)}


def _integer(value: Any, what: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    f = float(value)
    if not f.is_integer():
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(f)


def _json_default(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (Path, datetime.date)):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def canonical_json(obj: Any) -> str:
    """Sorted-key compact JSON (dataclasses, numpy values, paths and tuples are converted)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict) and obj:
        out: dict[str, Any] = {}
        for key, value in obj.items():
            out.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    return {prefix: obj}


def _differing_keys(a: Any, b: Any) -> list[str]:
    """Dotted paths of the leaves that differ between two JSON-like values (missing on one side counts)."""
    fa, fb = _flatten(a), _flatten(b)
    return sorted(
        k or "<root>"
        for k in fa.keys() | fb.keys()
        if k not in fa or k not in fb or canonical_json(fa[k]) != canonical_json(fb[k])
    )


def _canon_float(value: float) -> float | str:
    """Floats for `dump`: NaN becomes the string "nan" so that dumps compare equal with ==."""
    return "nan" if math.isnan(value) else value


def _sha256(blob: bytes) -> str:
    return hashlib.sha256(blob).hexdigest()


# ---------------------------------------------------------------------------------------------- schema

_SCHEMA = """
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE runs (
    run_id        INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL,
    seed          INTEGER NOT NULL,
    config_json   TEXT    NOT NULL,
    versions_json TEXT    NOT NULL,
    created       TEXT    NOT NULL,
    UNIQUE (name, seed)
);
CREATE TABLE generations (
    run_id             INTEGER NOT NULL REFERENCES runs (run_id) ON DELETE CASCADE,
    generation         INTEGER NOT NULL,
    best_final_fitness REAL,
    mean_final_fitness REAL,
    wall_s             REAL    NOT NULL,
    episodes           INTEGER NOT NULL,
    nonfinite          INTEGER NOT NULL,
    PRIMARY KEY (run_id, generation)
);
CREATE TABLE individuals (
    run_id           INTEGER NOT NULL,
    individual_id    INTEGER NOT NULL,
    generation_born  INTEGER NOT NULL,
    body_genome      TEXT    NOT NULL,
    brain_genotype   BLOB    NOT NULL,
    starting_fitness REAL,
    final_fitness    REAL,
    num_hinges       INTEGER NOT NULL,
    absolute_size    INTEGER NOT NULL,
    proportion       REAL,
    num_bricks       INTEGER NOT NULL,
    rel_num_limbs    REAL,
    symmetry         REAL,
    branching        REAL,
    coverage         REAL,
    PRIMARY KEY (run_id, individual_id),
    FOREIGN KEY (run_id, generation_born) REFERENCES generations (run_id, generation) ON DELETE CASCADE
);
CREATE INDEX individuals_by_generation ON individuals (run_id, generation_born);
CREATE TABLE parents (
    run_id    INTEGER NOT NULL,
    child_id  INTEGER NOT NULL,
    parent_id INTEGER NOT NULL,
    position  INTEGER NOT NULL CHECK (position IN (0, 1)),
    PRIMARY KEY (run_id, child_id, position),
    FOREIGN KEY (run_id, child_id) REFERENCES individuals (run_id, individual_id) ON DELETE CASCADE,
    FOREIGN KEY (run_id, parent_id) REFERENCES individuals (run_id, individual_id)
);
CREATE INDEX parents_by_parent ON parents (run_id, parent_id);
CREATE TABLE population (
    run_id        INTEGER NOT NULL,
    generation    INTEGER NOT NULL,
    rank          INTEGER NOT NULL,
    individual_id INTEGER NOT NULL,
    PRIMARY KEY (run_id, generation, rank),
    FOREIGN KEY (run_id, generation) REFERENCES generations (run_id, generation) ON DELETE CASCADE,
    FOREIGN KEY (run_id, individual_id) REFERENCES individuals (run_id, individual_id)
);
CREATE INDEX population_by_individual ON population (run_id, individual_id);
CREATE TABLE learning_curves (
    run_id        INTEGER NOT NULL,
    individual_id INTEGER NOT NULL,
    iteration     INTEGER NOT NULL,
    best_fitness  REAL,
    PRIMARY KEY (run_id, individual_id, iteration),
    FOREIGN KEY (run_id, individual_id) REFERENCES individuals (run_id, individual_id) ON DELETE CASCADE
);
CREATE TABLE trajectories (
    run_id        INTEGER NOT NULL,
    generation    INTEGER NOT NULL,
    individual_id INTEGER NOT NULL,
    samples       BLOB    NOT NULL,
    num_samples   INTEGER NOT NULL,
    PRIMARY KEY (run_id, generation),
    FOREIGN KEY (run_id, generation) REFERENCES generations (run_id, generation) ON DELETE CASCADE,
    FOREIGN KEY (run_id, individual_id) REFERENCES individuals (run_id, individual_id)
);
"""

_INDIVIDUAL_COLUMNS = (
    "individual_id, generation_born, body_genome, brain_genotype, starting_fitness, final_fitness, "
    "num_hinges, " + ", ".join(DESCRIPTOR_KEYS)
)


# ------------------------------------------------------------------------------------------------- DB


class ResultsDB:
    """An mjxevo results database (one SQLite file, any number of runs)."""

    def __init__(self, path: str | Path, *, readonly: bool = False) -> None:
        """Open (or, unless `readonly`, create) a results file. A read-only connection never writes the
        database (no schema, no journal mode change, no write lock on a running sweep); SQLite may still
        create the `-wal`/`-shm` companions a reader of a WAL file needs, so its folder must be writable."""
        self.path = Path(path)
        self.readonly = readonly
        if self.path.exists() and not self.path.is_file():
            raise ResultsDBError(f"{self.path}: not a file, so not an mjxevo results database")
        if readonly and not self.path.is_file():
            raise ResultsDBError(f"{self.path}: no such results file")
        if not readonly:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            if readonly:
                uri = f"{self.path.resolve().as_uri()}?mode=ro"
                self._conn = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_S, isolation_level=None)
            else:
                self._conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as e:
            raise ResultsDBError(f"{self.path}: cannot open as an SQLite database ({e})") from e
        try:
            self._open()
        except BaseException:
            self._conn.close()
            raise

    def _open(self) -> None:
        try:
            self._conn.execute("PRAGMA foreign_keys=ON")
            with self.snapshot() if self.readonly else self._transaction():
                tables = {r[0] for r in self._conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if not tables and self.readonly:
                    raise ResultsDBError(f"{self.path}: holds no tables, so not an mjxevo results database")
                if not tables:
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            self._conn.execute(statement)
                    self._conn.executemany(
                        "INSERT INTO meta (key, value) VALUES (?, ?)",
                        [
                            ("application", APPLICATION),
                            ("schema_version", str(SCHEMA_VERSION)),
                            ("created", _now()),
                        ],
                    )
                elif "meta" not in tables:
                    raise ResultsDBError(
                        f"{self.path}: an SQLite database but not an mjxevo results database "
                        f"(no meta table; tables: {', '.join(sorted(tables))})"
                    )
                meta = dict(self._conn.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as e:
            raise ResultsDBError(f"{self.path}: not an mjxevo results database ({e})") from e
        if meta.get("application") != APPLICATION or "schema_version" not in meta:
            raise ResultsDBError(
                f"{self.path}: an SQLite database but not an mjxevo results database "
                f"(meta application={meta.get('application')!r})"
            )
        if meta["schema_version"] != str(SCHEMA_VERSION):
            raise ResultsDBError(
                f"{self.path}: mjxevo results schema version {meta['schema_version']}, "
                f"this mjxevo reads version {SCHEMA_VERSION}"
            )
        if not self.readonly:
            self._set_journal()

    def _set_journal(self) -> None:
        # Only once the file is known to be ours: WAL mode is persistent, a foreign file is left as it was.
        try:
            mode = self._conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            self._conn.execute("PRAGMA synchronous=FULL")
        except sqlite3.DatabaseError as e:
            raise ResultsDBError(f"{self.path}: cannot switch to WAL journal mode ({e})") from e
        if str(mode).lower() != "wal":
            raise ResultsDBError(f"{self.path}: journal mode is {mode!r}, could not switch to WAL")

    # ------------------------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> ResultsDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def snapshot(self) -> Iterator[ResultsDB]:
        """A read transaction: the reads inside see one committed state of the file, whatever a
        writer commits meanwhile (WAL readers never block the writer)."""
        self._conn.execute("BEGIN DEFERRED")
        try:
            yield self
        finally:
            self._conn.execute("COMMIT")

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield self._conn
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

    # ------------------------------------------------------------------------------------------ runs

    def run_id(self, name: str, seed: int, config: Mapping[str, Any], versions: Mapping[str, Any]) -> int:
        """The id of run (name, seed), created if new. An existing run must have the same config
        (canonical JSON); its stored versions are kept as they were at creation."""
        seed = _integer(seed, "seed")
        config_json = canonical_json(config)
        with self._transaction() as c:
            row = c.execute("SELECT run_id, config_json FROM runs WHERE name = ? AND seed = ?", (name, seed)).fetchone()
            if row is not None:
                if row[1] != config_json:
                    keys = _differing_keys(json.loads(row[1]), json.loads(config_json))
                    raise ResultsDBError(
                        f"{self.path}: run {name!r} seed {seed} exists with a different config; "
                        f"differing keys: {', '.join(keys) or '<none: encoding differs>'}"
                    )
                return int(row[0])
            cursor = c.execute(
                "INSERT INTO runs (name, seed, config_json, versions_json, created) VALUES (?, ?, ?, ?, ?)",
                (name, seed, config_json, canonical_json(versions), _now()),
            )
            return int(cursor.lastrowid)  # type: ignore[arg-type]

    def runs(self) -> list[dict[str, Any]]:
        """All runs of the file: run_id, name, seed, config (dict), versions (dict), created."""
        rows = self._conn.execute(
            "SELECT run_id, name, seed, config_json, versions_json, created FROM runs ORDER BY run_id"
        ).fetchall()
        return [
            dict(run_id=r[0], name=r[1], seed=r[2], config=json.loads(r[3]), versions=json.loads(r[4]), created=r[5])
            for r in rows
        ]

    def _check_run(self, run_id: int) -> None:
        if self._conn.execute("SELECT 1 FROM runs WHERE run_id = ?", (run_id,)).fetchone() is None:
            raise KeyError(f"{self.path}: no run with run_id {run_id}")

    # ----------------------------------------------------------------------------------- generations

    def write_generation(self, run_id: int, record: GenerationRecord) -> None:
        """Write one generation, atomically: all its rows or none. Rewriting a generation is an error."""
        g = _integer(record.generation, "generation")
        try:
            with self._transaction() as c:
                self._check_run(run_id)
                if c.execute(
                    "SELECT 1 FROM generations WHERE run_id = ? AND generation = ?", (run_id, g)
                ).fetchone():
                    raise ResultsDBError(f"{self.path}: run {run_id} generation {g} is already written")
                self._insert_generation_row(run_id, record)
                self._insert_individuals(run_id, g, record.new_individuals)
                self._insert_population(run_id, g, record.population)
                self._insert_trajectory(run_id, g, record.best_trajectory)
        except sqlite3.IntegrityError as e:
            raise ResultsDBError(
                f"{self.path}: run {run_id} generation {g} contradicts the database ({e}); nothing was written"
            ) from e

    def _insert_generation_row(self, run_id: int, r: GenerationRecord) -> None:
        self._conn.execute(
            "INSERT INTO generations (run_id, generation, best_final_fitness, mean_final_fitness, wall_s, "
            "episodes, nonfinite) VALUES (?, ?, ?, ?, ?, ?, ?)",
            (
                run_id,
                _integer(r.generation, "generation"),
                _real(r.best_final_fitness),
                _real(r.mean_final_fitness),
                float(r.wall_s),
                _integer(r.episodes, "episodes"),
                _integer(r.nonfinite, "nonfinite"),
            ),
        )

    def _insert_individuals(self, run_id: int, generation: int, individuals: Sequence[IndividualRecord]) -> None:
        c = self._conn
        for ind in individuals:
            iid = _integer(ind.individual_id, "individual_id")
            if _integer(ind.generation_born, "generation_born") != generation:
                raise ResultsDBError(
                    f"{self.path}: individual {iid} has generation_born {ind.generation_born} "
                    f"but is written with generation {generation}"
                )
            if set(ind.descriptors) != set(DESCRIPTOR_KEYS):
                raise ResultsDBError(
                    f"{self.path}: individual {iid} descriptors {sorted(ind.descriptors)}, "
                    f"expected {sorted(DESCRIPTOR_KEYS)}"
                )
            brain = np.asarray(ind.brain_genotype)
            if brain.ndim != 1:
                raise ResultsDBError(f"{self.path}: individual {iid} brain_genotype has shape {brain.shape}")
            descriptors = [
                _integer(ind.descriptors[k], f"descriptor {k}") if k in _INTEGER_DESCRIPTORS else _real(ind.descriptors[k])
                for k in DESCRIPTOR_KEYS
            ]
            c.execute(
                f"INSERT INTO individuals (run_id, {_INDIVIDUAL_COLUMNS}) VALUES ({', '.join('?' * 15)})",
                (
                    run_id,
                    iid,
                    generation,
                    str(ind.body_genome),
                    encode_array(brain),
                    _real(ind.starting_fitness),
                    _real(ind.final_fitness),
                    _integer(ind.num_hinges, "num_hinges"),
                    *descriptors,
                ),
            )
            if len(ind.parents) > 2:
                raise ResultsDBError(f"{self.path}: individual {iid} has {len(ind.parents)} parents (at most 2)")
            c.executemany(
                "INSERT INTO parents (run_id, child_id, parent_id, position) VALUES (?, ?, ?, ?)",
                [(run_id, iid, _integer(p, "parent id"), pos) for pos, p in enumerate(ind.parents)],
            )
            curve = np.asarray(ind.learning_curve, dtype=np.float64).reshape(-1)
            c.executemany(
                "INSERT INTO learning_curves (run_id, individual_id, iteration, best_fitness) VALUES (?, ?, ?, ?)",
                [(run_id, iid, it, _real(v)) for it, v in enumerate(curve.tolist())],
            )

    def _insert_population(self, run_id: int, generation: int, population: Sequence[int]) -> None:
        self._conn.executemany(
            "INSERT INTO population (run_id, generation, rank, individual_id) VALUES (?, ?, ?, ?)",
            [(run_id, generation, rank, _integer(i, "population id")) for rank, i in enumerate(population)],
        )

    def _insert_trajectory(self, run_id: int, generation: int, trajectory: tuple[int, np.ndarray] | None) -> None:
        if trajectory is None:
            return
        iid, samples = trajectory
        samples = np.asarray(samples, dtype=np.float64)
        if samples.ndim != 2 or samples.shape[1] != TRAJECTORY_COLUMNS:
            raise ResultsDBError(
                f"{self.path}: generation {generation} trajectory has shape {samples.shape}, "
                f"expected (S, {TRAJECTORY_COLUMNS})"
            )
        self._conn.execute(
            "INSERT INTO trajectories (run_id, generation, individual_id, samples, num_samples) VALUES (?, ?, ?, ?, ?)",
            (run_id, generation, _integer(iid, "trajectory individual id"), encode_array(samples), samples.shape[0]),
        )

    def last_generation(self, run_id: int) -> int | None:
        """The highest generation written for the run, or None if none is."""
        row = self._conn.execute("SELECT MAX(generation) FROM generations WHERE run_id = ?", (run_id,)).fetchone()
        return None if row[0] is None else int(row[0])

    def delete_generations_after(self, run_id: int, generation: int) -> None:
        """Drop generations > `generation` with their population, trajectories and the individuals born in
        them (with their parents rows and learning curves), atomically. For resuming a run."""
        args = (run_id, _integer(generation, "generation"))
        born_after = "SELECT individual_id FROM individuals WHERE run_id = ?1 AND generation_born > ?2"
        with self._transaction() as c:
            c.execute("DELETE FROM trajectories WHERE run_id = ?1 AND generation > ?2", args)
            c.execute("DELETE FROM population WHERE run_id = ?1 AND generation > ?2", args)
            c.execute(f"DELETE FROM learning_curves WHERE run_id = ?1 AND individual_id IN ({born_after})", args)
            c.execute(f"DELETE FROM parents WHERE run_id = ?1 AND child_id IN ({born_after})", args)
            c.execute("DELETE FROM individuals WHERE run_id = ?1 AND generation_born > ?2", args)
            c.execute("DELETE FROM generations WHERE run_id = ?1 AND generation > ?2", args)

    # ----------------------------------------------------------------------------------------- reads

    def population(self, run_id: int, generation: int) -> list[int]:
        """The population list (individual ids in rank order) after `generation`."""
        if self._conn.execute(
            "SELECT 1 FROM generations WHERE run_id = ? AND generation = ?", (run_id, generation)
        ).fetchone() is None:
            raise KeyError(f"{self.path}: run {run_id} has no generation {generation}")
        rows = self._conn.execute(
            "SELECT individual_id FROM population WHERE run_id = ? AND generation = ? ORDER BY rank",
            (run_id, generation),
        ).fetchall()
        return [int(r[0]) for r in rows]

    def members(self, run_id: int) -> list[dict[str, Any]]:
        """Every population member of every generation of a run, by generation and rank, without the
        genomes: generation, rank, individual_id, generation_born, starting_fitness, final_fitness,
        num_hinges and the descriptors (NULL reads as NaN)."""
        self._check_run(run_id)
        rows = self._conn.execute(
            "SELECT p.generation, p.rank, i.individual_id, i.generation_born, i.starting_fitness, i.final_fitness, "
            "i.num_hinges, " + ", ".join(f"i.{k}" for k in DESCRIPTOR_KEYS) + " "
            "FROM population p JOIN individuals i USING (run_id, individual_id) "
            "WHERE p.run_id = ? ORDER BY p.generation, p.rank",
            (run_id,),
        ).fetchall()
        return [
            dict(
                generation=int(r[0]),
                rank=int(r[1]),
                individual_id=int(r[2]),
                generation_born=int(r[3]),
                starting_fitness=_unreal(r[4]),
                final_fitness=_unreal(r[5]),
                num_hinges=int(r[6]),
                **_descriptors(r[7:]),
            )
            for r in rows
        ]

    def individual(self, run_id: int, individual_id: int) -> IndividualRecord:
        row = self._conn.execute(
            f"SELECT {_INDIVIDUAL_COLUMNS} FROM individuals WHERE run_id = ? AND individual_id = ?",
            (run_id, individual_id),
        ).fetchone()
        if row is None:
            raise KeyError(f"{self.path}: run {run_id} has no individual {individual_id}")
        return self._individual_from_row(run_id, row)

    def individuals(self, run_id: int, generation_born: int | None = None) -> list[IndividualRecord]:
        """All individuals of a run (or those born in one generation), by individual_id."""
        where, args = ("run_id = ?", (run_id,)) if generation_born is None else (
            "run_id = ? AND generation_born = ?",
            (run_id, generation_born),
        )
        rows = self._conn.execute(
            f"SELECT {_INDIVIDUAL_COLUMNS} FROM individuals WHERE {where} ORDER BY individual_id", args
        ).fetchall()
        return [self._individual_from_row(run_id, r) for r in rows]

    def _individual_from_row(self, run_id: int, row: Sequence[Any]) -> IndividualRecord:
        iid = int(row[0])
        parents = tuple(
            int(r[0])
            for r in self._conn.execute(
                "SELECT parent_id FROM parents WHERE run_id = ? AND child_id = ? ORDER BY position", (run_id, iid)
            )
        )
        curve = np.array(
            [
                _unreal(r[0])
                for r in self._conn.execute(
                    "SELECT best_fitness FROM learning_curves WHERE run_id = ? AND individual_id = ? ORDER BY iteration",
                    (run_id, iid),
                )
            ],
            dtype=np.float64,
        )
        return IndividualRecord(
            individual_id=iid,
            generation_born=int(row[1]),
            parents=parents,
            body_genome=row[2],
            brain_genotype=decode_array(row[3]),
            starting_fitness=_unreal(row[4]),
            final_fitness=_unreal(row[5]),
            num_hinges=int(row[6]),
            descriptors=_descriptors(row[7:]),
            learning_curve=curve,
        )

    def generations(self, run_id: int) -> list[dict[str, Any]]:
        """The run's generations rows as dicts (all columns), by generation; NULL fitness reads as NaN."""
        rows = self._conn.execute(
            "SELECT run_id, generation, best_final_fitness, mean_final_fitness, wall_s, episodes, nonfinite "
            "FROM generations WHERE run_id = ? ORDER BY generation",
            (run_id,),
        ).fetchall()
        return [
            dict(
                run_id=int(r[0]),
                generation=int(r[1]),
                best_final_fitness=_unreal(r[2]),
                mean_final_fitness=_unreal(r[3]),
                wall_s=float(r[4]),
                episodes=int(r[5]),
                nonfinite=int(r[6]),
            )
            for r in rows
        ]

    def trajectory(self, run_id: int, generation: int) -> tuple[int, np.ndarray] | None:
        """(individual_id, samples (S, 7)) of the generation's best robot, or None if none was stored."""
        row = self._conn.execute(
            "SELECT individual_id, samples, num_samples FROM trajectories WHERE run_id = ? AND generation = ?",
            (run_id, generation),
        ).fetchone()
        if row is None:
            return None
        return int(row[0]), decode_array(row[1], (int(row[2]), TRAJECTORY_COLUMNS))

    def dump(self, run_id: int) -> dict[str, Any]:
        """A canonical dump of everything of one run, comparable with ==, without wall-clock fields
        (wall_s, created). NaN is the string "nan"; BLOBs are their sha256 (and lengths)."""
        row = self._conn.execute(
            "SELECT name, seed, config_json, versions_json FROM runs WHERE run_id = ?", (run_id,)
        ).fetchone()
        if row is None:
            raise KeyError(f"{self.path}: no run with run_id {run_id}")
        c = self._conn
        generations = [
            {k: (_canon_float(v) if isinstance(v, float) else v) for k, v in g.items() if k not in ("wall_s", "run_id")}
            for g in self.generations(run_id)
        ]
        individuals = []
        for r in c.execute(
            f"SELECT {_INDIVIDUAL_COLUMNS} FROM individuals WHERE run_id = ? ORDER BY individual_id", (run_id,)
        ).fetchall():
            ind = self._individual_from_row(run_id, r)
            individuals.append(
                dict(
                    individual_id=ind.individual_id,
                    generation_born=ind.generation_born,
                    parents=list(ind.parents),
                    body_genome=ind.body_genome,
                    brain_sha256=_sha256(r[3]),
                    brain_size=len(r[3]) // 8,
                    starting_fitness=_canon_float(ind.starting_fitness),
                    final_fitness=_canon_float(ind.final_fitness),
                    num_hinges=ind.num_hinges,
                    descriptors={
                        k: (v if isinstance(v, int) else _canon_float(v)) for k, v in ind.descriptors.items()
                    },
                    learning_curve=[_canon_float(v) for v in ind.learning_curve.tolist()],
                )
            )
        population: dict[int, list[int]] = {}
        for g, iid in c.execute(
            "SELECT generation, individual_id FROM population WHERE run_id = ? ORDER BY generation, rank", (run_id,)
        ):
            population.setdefault(int(g), []).append(int(iid))
        trajectories = [
            dict(generation=int(g), individual_id=int(i), num_samples=int(n), samples_sha256=_sha256(s))
            for g, i, s, n in c.execute(
                "SELECT generation, individual_id, samples, num_samples FROM trajectories WHERE run_id = ? "
                "ORDER BY generation",
                (run_id,),
            )
        ]
        return dict(
            run=dict(name=row[0], seed=int(row[1]), config=json.loads(row[2]), versions=json.loads(row[3])),
            generations=generations,
            individuals=individuals,
            population=population,
            trajectories=trajectories,
        )


def results_path(path: str | Path) -> Path:
    """A results file, or the `results.sqlite` of a run's or sweep's output folder; an error naming
    the path if there is none or it is empty."""
    p = Path(path)
    if p.is_dir():
        p = p / RESULTS_FILE
    if not p.is_file():
        raise ResultsDBError(f"{path}: no such results file (expected {RESULTS_FILE} or a folder holding it)")
    if p.stat().st_size == 0:
        raise ResultsDBError(f"{p}: empty file, not an mjxevo results database")
    return p


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
