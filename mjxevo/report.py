"""The paper's figures from results databases (SPEC §8.3), and the tables behind them as CSV.

A *condition* is a config name (e.g. `navigation-asexual-darwinian-reference`); its runs are that
config's seeds, from one results file or several (a study run as several sweeps). Per condition and
generation the report averages, over runs, each run's population mean and best final fitness
(the `generations` table) with 95 % bands of ±1.96 standard errors over runs (SE = sample standard
deviation / √n), as the paper's curves; it draws the last generation's final fitness of all
population members pooled over runs as boxplots with the mean as a red dot, and, for navigation, each
run's best robot's path in the last generation with the two targets (or, `rerun_best`, the paper's
figure: the condition's 10 best robots of that generation rerun on C MuJoCo). The last generation of a
condition is the last that every one of its runs has reached, so that a sweep still running is
compared at equal age. Conditions of one task are compared pairwise on that pooled last generation
with Welch's t-test and the Mann-Whitney U test, the authors' tests. Generations count from 0
everywhere, as in the database: the paper's 30th generation is generation 29.

Non-finite values (NaN, ±∞; SPEC §0 row 20) are left out of every mean and band and counted.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import math
import re
import sys
import warnings
from collections.abc import Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mjxevo.store import DESCRIPTOR_KEYS, ResultsDB, ResultsDBError, results_path
from mjxevo.store.files import atomic_write
from mjxevo.tasks import NAVIGATION_TARGETS, TARGET_RANGE

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Z95 = 1.96  # the paper's band: mean ± 1.96·SE


@dataclasses.dataclass(frozen=True)
class RunData:
    """One run's per-generation summary and its population members, read from a results file."""

    path: Path
    run_id: int
    name: str  # the run's name in its file, e.g. navigation-asexual-darwinian/seed3
    condition: str  # the config's name
    seed: int
    config: dict[str, Any]
    generations: np.ndarray  # (G,) int, 0..G-1
    mean_final: np.ndarray  # (G,) population mean final fitness (finite members)
    best_final: np.ndarray  # (G,) population best final fitness
    members: tuple[dict[str, Any], ...]  # ResultsDB.members rows
    trajectories: dict[int, np.ndarray]  # generation -> (S, 7) samples of its best robot


@dataclasses.dataclass(frozen=True)
class Condition:
    """One config name's runs (its seeds), from any number of files."""

    name: str
    task: str
    brain_reproduction: str
    inheritance: str
    profile: str
    runs: tuple[RunData, ...]

    @property
    def last_generation(self) -> int:
        """The last generation every run of the condition has written."""
        return min(int(r.generations[-1]) for r in self.runs)


def load_runs(paths: Sequence[str | Path]) -> list[RunData]:
    """Every run of every file, in file then run order, each file read read-only and as one snapshot
    (a sweep may be writing it). A run (name and seed) in two files is an error, as is a file without
    runs; a run without a generation yet (a sweep just started) is left out with a warning."""
    if not paths:
        raise ValueError("no results files given")
    runs: list[RunData] = []
    seen: dict[tuple[str, int], Path] = {}
    for given in paths:
        path = results_path(given)
        with ResultsDB(path, readonly=True) as db, db.snapshot():
            stored = db.runs()
            if not stored:
                raise ResultsDBError(f"{path}: holds no runs")
            for r in stored:
                condition = str(r["config"].get("name", r["name"].split("/")[0]))
                key = (condition, int(r["seed"]))
                if key in seen:
                    raise ResultsDBError(
                        f"{path}: run {r['name']!r} (config {condition!r}, seed {key[1]}) is also in {seen[key]}; "
                        "give each run once"
                    )
                seen[key] = path
                gens = db.generations(r["run_id"])
                if not gens:
                    print(f"mjxevo report: warning: {path}: run {r['name']!r} has no generation yet; left out", file=sys.stderr)
                    continue
                trajectories = {}
                for g in gens:
                    t = db.trajectory(r["run_id"], g["generation"])
                    if t is not None:
                        trajectories[g["generation"]] = t[1]
                runs.append(
                    RunData(
                        path=path,
                        run_id=int(r["run_id"]),
                        name=str(r["name"]),
                        condition=condition,
                        seed=int(r["seed"]),
                        config=r["config"],
                        generations=np.array([g["generation"] for g in gens], dtype=np.int64),
                        mean_final=np.array([g["mean_final_fitness"] for g in gens], dtype=np.float64),
                        best_final=np.array([g["best_final_fitness"] for g in gens], dtype=np.float64),
                        members=tuple(db.members(r["run_id"])),
                        trajectories=trajectories,
                    )
                )
    if not runs:
        raise ResultsDBError(f"{', '.join(map(str, paths))}: no run has a generation written yet")
    return runs


def conditions(runs: Sequence[RunData]) -> list[Condition]:
    """The runs grouped by config name, in first-seen order, runs by seed. Runs of one condition whose
    task, brain reproduction, inheritance or profile differ are an error (they would be averaged
    together); other config differences (engine, physics) are reported on stderr."""
    grouped: dict[str, list[RunData]] = {}
    for r in runs:
        grouped.setdefault(r.condition, []).append(r)
    out = []
    for name, rs in grouped.items():
        rs.sort(key=lambda r: r.seed)
        first = rs[0].config
        for r in rs[1:]:
            differ = sorted(k for k in set(first) | set(r.config) if first.get(k) != r.config.get(k))
            design = [k for k, a, b in zip(_DESIGN, _design(first), _design(r.config)) if a != b]
            if design:
                raise ResultsDBError(
                    f"{r.path}: run {name!r} seed {r.seed} differs from seed {rs[0].seed} ({rs[0].path}) in "
                    f"{', '.join(design)}; a condition's runs must share them"
                )
            if differ:
                print(
                    f"mjxevo report: warning: {name!r} seed {r.seed} differs from seed {rs[0].seed} in "
                    f"{', '.join(differ)}; averaged together",
                    file=sys.stderr,
                )
        out.append(Condition(name, *_design(first), runs=tuple(rs)))
    return out


_DESIGN = ("task", "brain_reproduction", "inheritance", "profile")


def _design(config: dict[str, Any]) -> tuple[str, str, str, str]:
    # A stored config holds the profile in its semantics (ExperimentConfig.to_dict).
    profile = config.get("profile", config.get("semantics", {}).get("profile", "?"))
    return str(config["task"]), str(config["brain_reproduction"]), str(config["inheritance"]), str(profile)


def mean_ci95(values: Sequence[float] | np.ndarray) -> tuple[float, float, int, int]:
    """(mean, half width of the ±1.96·SE band, finite count, non-finite count) of the finite values.
    The band is NaN below two finite values, the mean NaN with none."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    n, bad = int(finite.size), int(v.size - finite.size)
    if n == 0:
        return math.nan, math.nan, 0, bad
    mean = float(finite.mean())
    half = Z95 * float(finite.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
    return mean, half, n, bad


def fitness_by_generation(cond: Condition) -> list[dict[str, Any]]:
    """One row per generation that at least one run has: the run means of the population mean and best
    final fitness, their bands, how many runs have the generation and how many of those gave a
    non-finite mean or best (left out of that column's mean and band)."""
    last = max(int(r.generations[-1]) for r in cond.runs)
    rows = []
    for g in range(last + 1):
        means = [r.mean_final[r.generations == g][0] for r in cond.runs if g in r.generations]
        bests = [r.best_final[r.generations == g][0] for r in cond.runs if g in r.generations]
        m, m_ci, _, _ = mean_ci95(means)
        b, b_ci, _, _ = mean_ci95(bests)
        finite_bests = [x for x in bests if np.isfinite(x)]
        rows.append(
            dict(
                condition=cond.name,
                task=cond.task,
                profile=cond.profile,
                brain_reproduction=cond.brain_reproduction,
                inheritance=cond.inheritance,
                generation=g,
                runs=len(means),
                mean_final_fitness=m,
                mean_ci95=m_ci,
                best_final_fitness=b,
                best_ci95=b_ci,
                best_of_runs=float(max(finite_bests)) if finite_bests else math.nan,
                nonfinite_runs=sum(not (np.isfinite(x) and np.isfinite(y)) for x, y in zip(means, bests)),
            )
        )
    return rows


def last_population(cond: Condition) -> np.ndarray:
    """Final fitness of every population member of the condition's last generation, pooled over runs
    (non-finite values included; callers filter)."""
    g = cond.last_generation
    return np.array(
        [m["final_fitness"] for r in cond.runs for m in r.members if m["generation"] == g], dtype=np.float64
    )


def population_rows(cond: Condition) -> list[dict[str, Any]]:
    """Every population member of every generation of every run, with its fitness before and after
    learning (the authors' 'before', 'after' and 'learning_delta' columns) and its descriptors."""
    rows = []
    for r in cond.runs:
        for m in r.members:
            rows.append(
                dict(
                    condition=cond.name,
                    seed=r.seed,
                    generation=m["generation"],
                    rank=m["rank"],
                    individual_id=m["individual_id"],
                    generation_born=m["generation_born"],
                    starting_fitness=m["starting_fitness"],
                    final_fitness=m["final_fitness"],
                    learning_delta=m["final_fitness"] - m["starting_fitness"],
                    num_hinges=m["num_hinges"],
                    **{k: m[k] for k in DESCRIPTOR_KEYS},
                )
            )
    return rows


def last_generation_tests(conds: Sequence[Condition]) -> list[dict[str, Any]]:
    """Each pair of conditions of one task compared on their last generation's members pooled over
    runs (finite values), as the boxplots: Welch's t-test and the two-sided Mann-Whitney U
    (Wilcoxon rank-sum) test, the tests of the authors' analysis (§8.3). NaN where a side has fewer
    than two values; Welch's p is NaN for two equal constant samples (0 for two unequal ones)."""
    rows = []
    for i, a in enumerate(conds):
        for b in conds[i + 1 :]:
            if a.task != b.task:
                continue
            x, y = (v[np.isfinite(v)] for v in (last_population(a), last_population(b)))
            enough = x.size > 1 and y.size > 1
            rows.append(
                dict(
                    task=a.task,
                    condition_a=a.name,
                    condition_b=b.name,
                    generation_a=a.last_generation,
                    generation_b=b.last_generation,
                    n_a=int(x.size),
                    n_b=int(y.size),
                    mean_a=float(x.mean()) if x.size else math.nan,
                    mean_b=float(y.mean()) if y.size else math.nan,
                    **(_tests(x, y) if enough else dict(welch_p=math.nan, mann_whitney_p=math.nan)),
                )
            )
    return rows


def _tests(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    from scipy import stats

    with warnings.catch_warnings():  # constant samples: scipy warns and gives NaN, which is the answer
        warnings.simplefilter("ignore", RuntimeWarning)
        return dict(
            welch_p=float(stats.ttest_ind(x, y, equal_var=False).pvalue),
            mann_whitney_p=float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue),
        )


def _csv(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in row.items()})  # exact
    return buf.getvalue()


FITNESS_COLUMNS = (
    "condition", "task", "profile", "brain_reproduction", "inheritance", "generation", "runs",
    "mean_final_fitness", "mean_ci95", "best_final_fitness", "best_ci95", "best_of_runs", "nonfinite_runs",
)  # fmt: skip
TEST_COLUMNS = (
    "task", "condition_a", "condition_b", "generation_a", "generation_b", "n_a", "n_b", "mean_a", "mean_b",
    "welch_p", "mann_whitney_p",
)  # fmt: skip
POPULATION_COLUMNS = (
    "condition", "seed", "generation", "rank", "individual_id", "generation_born", "starting_fitness",
    "final_fitness", "learning_delta", "num_hinges", *DESCRIPTOR_KEYS,
)  # fmt: skip


# ------------------------------------------------------------------------------------------- figures


def _save(fig: Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    atomic_write(path, buf.getvalue())


def _figure(*args: Any, **kwargs: Any) -> Figure:
    # The object API with the Agg canvas: no pyplot state, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def plot_fitness(conds: Sequence[Condition], task: str, path: Path) -> Figure:
    """Mean and best final fitness per generation, up to each condition's last common generation (the
    CSV has the later ones, from fewer runs). Generations count from 0, as in the database."""
    from matplotlib.ticker import MaxNLocator

    fig = _figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2, sharex=True)
    for cond in conds:
        rows = fitness_by_generation(cond)[: cond.last_generation + 1]
        g = np.array([r["generation"] for r in rows])
        for ax, key in zip(axes, ("mean", "best")):
            y = np.array([r[f"{key}_final_fitness"] for r in rows])
            ci = np.array([r[f"{key}_ci95"] for r in rows])  # NaN (no band) with one run
            (line,) = ax.plot(g, y, marker="." if g.size == 1 else None, label=f"{cond.name} ({len(cond.runs)} runs)")
            ax.fill_between(g, y - ci, y + ci, color=line.get_color(), alpha=0.2, linewidth=0)
    for ax, title in zip(axes, ("mean final fitness of the population", "best final fitness of the population")):
        ax.set_title(f"{task}: {title}", fontsize=10)
        ax.set_xlabel("generation (0: the initial population)")
        ax.grid(alpha=0.3)
    axes[0].xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].set_ylabel("fitness (mean over runs, ±1.96 SE)")
    axes[1].legend(fontsize=7, loc="best")
    _save(fig, path)
    return fig


def plot_last_generation(conds: Sequence[Condition], task: str, path: Path) -> Figure:
    fig = _figure(figsize=(max(4.0, 1.6 * len(conds) + 1.5), 4.5))
    ax = fig.subplots()
    data = []
    for cond in conds:
        v = last_population(cond)
        data.append(v[np.isfinite(v)])
    labels = [f"{c.name}\n(generation {c.last_generation}, {len(c.runs)} runs)" for c in conds]
    ax.boxplot([d if d.size else [math.nan] for d in data], tick_labels=labels)
    ax.plot(range(1, len(data) + 1), [d.mean() if d.size else math.nan for d in data], "o", color="red", label="mean")
    ax.set_ylabel("final fitness")
    ax.set_title(f"{task}: the last generation's population, pooled over runs", fontsize=10)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    _save(fig, path)
    return fig


RERUN_BEST = 10  # the paper's trajectory figure: the 10 best robots of the last generation, rerun


def rerun_best_paths(cond: Condition, count: int = RERUN_BEST, pool: Executor | None = None) -> tuple[np.ndarray, list[tuple[RunData, dict[str, Any]]]]:
    """The (x, y) paths of the condition's `count` best robots of its last generation (`best_members`),
    each rerun on C MuJoCo for one episode of its run's own task, semantics, physics and length
    (`mjxevo.rerun`; on `pool`'s processes if given), as the original's `acquire_trajectories.py`: an
    array (robots, 2, samples) in best-first order (runs of other lengths padded with NaN at the end),
    and the robots."""
    from mjxevo.rerun import rerun_path

    best = best_members(cond, count)
    jobs = [(str(run.path), run.name, int(m["individual_id"])) for run, m in best]
    paths = list(pool.map(rerun_path, *zip(*jobs))) if pool is not None and jobs else [rerun_path(*job) for job in jobs]
    samples = max((len(p) for p in paths), default=0)
    out = np.full((len(paths), 2, samples), np.nan)
    for k, p in enumerate(paths):
        out[k, :, : len(p)] = p.T
    return out, best


def _trim(xy: np.ndarray) -> np.ndarray:
    """A (2, samples) path as (samples, 2) without its NaN padding at the end."""
    finite = np.flatnonzero(np.isfinite(xy).all(axis=0))
    return xy[:, : finite[-1] + 1].T if finite.size else xy[:, :0].T


def plot_trajectories(cond: Condition, path: Path, rerun: np.ndarray | None = None) -> Figure:
    """Navigation paths with the two targets (radius 0.1): each run's best robot of the last generation
    from its stored samples, or `rerun` (robots, 2, samples) from `rerun_best_paths`."""
    from matplotlib.patches import Circle

    fig = _figure(figsize=(5, 5.5))
    ax = fig.subplots()
    g = cond.last_generation
    end = "tab:blue" if cond.brain_reproduction == "asexual" else "tab:green"
    paths = []
    if rerun is not None:
        paths = [t for t in map(_trim, rerun) if len(t)]
    else:
        for r in cond.runs:
            samples = r.trajectories.get(g)
            if samples is None:
                print(f"mjxevo report: warning: {r.path}: {cond.name!r} seed {r.seed} has no trajectory for generation {g}", file=sys.stderr)
                continue
            paths.append(samples[:, :2])
    for samples in paths:
        ax.plot(samples[:, 0], samples[:, 1], linewidth=0.8, alpha=0.8)
        ax.plot(samples[0, 0], samples[0, 1], "s", color="purple", markersize=5)
        ax.plot(samples[-1, 0], samples[-1, 1], "s", color=end, markersize=5)
    for tx, ty in NAVIGATION_TARGETS:
        ax.add_patch(Circle((tx, ty), TARGET_RANGE, color="gold", alpha=0.8))
    ax.plot(0.0, 0.0, alpha=0.0)  # the start, so the view holds it with the targets even with no path
    ax.autoscale_view()  # patches alone do not rescale the axes
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    what = (f"the {len(paths)} best robots of generation {g}, rerun" if rerun is not None
            else f"the best robot of {len(paths)} of {len(cond.runs)} runs, generation {g}")
    ax.set_title(f"{cond.name}: {what}", fontsize=9)
    ax.grid(alpha=0.3)
    _save(fig, path)
    return fig


BEST_BODIES = 5  # the paper's images of the 5 best robots
_MODULE_COLOURS = {"CORE": "gold", "BRICK": "tab:blue", "HINGE": "tab:red"}


def best_members(cond: Condition, count: int = BEST_BODIES) -> list[tuple[RunData, dict[str, Any]]]:
    """The condition's `count` best population members of its last generation, pooled over runs, by
    final fitness (non-finite last; runs in seed order, then rank, break ties)."""
    from mjxevo.evolve.population import rank_fitness

    g = cond.last_generation
    pool = [(r, m) for r in cond.runs for m in r.members if m["generation"] == g]
    key = [-rank_fitness(m["final_fitness"]) for _, m in pool]  # as the runs rank them
    return [pool[i] for i in np.argsort(key, kind="stable")[:count]]


def plot_best_bodies(cond: Condition, path: Path) -> Figure:
    """The best robots of the last generation seen from above in the grid frame (front +x, left +y,
    SPEC §2.6), the original's 2-D body drawings: core, bricks and hinges as unit cells joined to their
    parents, a hinge turned by π/2 relative to its parent hatched, modules above or below the core's
    plane outlined dashed with their height."""
    from matplotlib.patches import Rectangle

    from mjxevo.body import develop
    from mjxevo.body import genotype as body_genotype
    from mjxevo.rerun import stored_semantics

    best = best_members(cond)
    fig = _figure(figsize=(2.6 * max(len(best), 1), 3.0))
    axes = fig.subplots(1, max(len(best), 1), squeeze=False)[0]
    genomes: dict[tuple[Path, int, int], str] = {}
    for results in dict.fromkeys(run.path for run, _ in best):  # each file opened once
        with ResultsDB(results, readonly=True) as db:
            for run, m in best:
                if run.path == results:
                    genomes[results, run.run_id, m["individual_id"]] = db.individual(run.run_id, m["individual_id"]).body_genome
    for ax, (run, m) in zip(axes, best):
        # each robot with its own run's rule: runs of one condition may differ in semantics overrides
        rule = stored_semantics(run.config, f"{run.path}: run {run.name!r}").cppn_rule
        genome = genomes[run.path, run.run_id, m["individual_id"]]
        body = develop(body_genotype.deserialize(genome, f"{run.path}: individual {m['individual_id']}"), rule)
        cells = body.grid_positions()
        for mod, (x, y, z) in zip(body.modules, cells):
            if mod.parent >= 0:
                px, py, _ = cells[mod.parent]
                ax.plot([px, x], [py, y], color="0.3", linewidth=1, zorder=1)
            # a cell off the core's plane is drawn smaller and shifted by its height, over any cell below it
            half, cx, cy = (0.42, x, y) if not z else (0.26, x + 0.16 * np.sign(z), y + 0.16 * np.sign(z))
            ax.add_patch(Rectangle((cx - half, cy - half), 2 * half, 2 * half, facecolor=_MODULE_COLOURS[mod.type.name],
                                   edgecolor="black", linestyle="--" if z else "-", hatch="//" if mod.type.name == "HINGE" and mod.rotation else None,
                                   alpha=0.9, zorder=3 if z else 2))
            if z:
                ax.text(cx, cy, f"{z:+d}", ha="center", va="center", fontsize=6, zorder=4)
        xs, ys = [c[0] for c in cells], [c[1] for c in cells]
        ax.set_xlim(min(xs) - 0.7, max(xs) + 0.7)
        ax.set_ylim(min(ys) - 0.7, max(ys) + 0.7)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"seed {run.seed}, #{m['individual_id']}\nfitness {m['final_fitness']:.3g}", fontsize=8)
    for ax in axes[len(best):]:
        ax.set_axis_off()
    fig.suptitle(f"{cond.name}: the {len(best)} best of generation {cond.last_generation} (core gold, brick blue, hinge red)", fontsize=9)
    _save(fig, path)
    return fig


def _file_name(name: str) -> str:
    # Config names are file-safe (config.RUN_NAME); a hand-made database may hold others.
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


# -------------------------------------------------------------------------------------------- report


def write_report(paths: Sequence[str | Path], out: str | Path, *, plots: bool = True, rerun_best: int = 0,
                 workers: int = 1) -> dict[str, Any]:
    """Read the results files, write the CSV tables (and the figures) to `out`, each file atomically.
    With `rerun_best` > 0, each navigation condition's that many best robots of its last generation are
    rerun on C MuJoCo (`rerun_best_paths`, on `workers` processes): their paths go to
    `trajectories_<condition>.npy` and its figure. Returns the per-condition summary of the last
    generation and the files written."""
    if rerun_best < 0:
        raise ValueError(f"rerun_best must be >= 0, got {rerun_best}")
    conds = conditions(load_runs(paths))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    fitness_rows = [row for c in conds for row in fitness_by_generation(c)]
    population = [row for c in conds for row in population_rows(c)]
    for name, rows, cols in (
        ("fitness_by_generation.csv", fitness_rows, FITNESS_COLUMNS),
        ("population.csv", population, POPULATION_COLUMNS),
        ("last_generation_tests.csv", last_generation_tests(conds), TEST_COLUMNS),
    ):
        atomic_write(out / name, _csv(rows, cols))
        written.append(out / name)
    reran: dict[str, np.ndarray] = {}
    # fewer than rerun_best where a generation has fewer members
    picks = {c.name: len(best_members(c, rerun_best)) for c in conds if rerun_best and c.task == "navigation"}
    with contextlib.ExitStack() as stack:
        pool = None
        if workers > 1 and sum(picks.values()) > 1:
            from mjxevo.sim.cpu_pool import process_pool

            pool = stack.enter_context(process_pool(min(workers, sum(picks.values()))))
        for c in (c for c in conds if c.name in picks):
            print(f"mjxevo report: {c.name}: rerunning its {picks[c.name]} best robots of generation {c.last_generation} on C MuJoCo",
                  file=sys.stderr, flush=True)
            reran[c.name], _ = rerun_best_paths(c, rerun_best, pool)
            buf = io.BytesIO()
            np.save(buf, reran[c.name])
            name = out / f"trajectories_{_file_name(c.name)}.npy"
            atomic_write(name, buf.getvalue())
            written.append(name)
    if plots:
        for task in dict.fromkeys(c.task for c in conds):
            same = [c for c in conds if c.task == task]
            for fn, name in ((plot_fitness, f"fitness_{task}.png"), (plot_last_generation, f"last_generation_{task}.png")):
                fn(same, task, out / name)
                written.append(out / name)
        for c in conds:
            name = out / f"best_bodies_{_file_name(c.name)}.png"
            plot_best_bodies(c, name)
            written.append(name)
            if c.task == "navigation":
                name = out / f"trajectories_{_file_name(c.name)}.png"
                plot_trajectories(c, name, reran.get(c.name))
                written.append(name)
    summary = []
    for c in conds:
        row = next(r for r in fitness_by_generation(c) if r["generation"] == c.last_generation)
        pooled_bad = mean_ci95(last_population(c))[3]
        summary.append(
            dict(
                condition=c.name,
                runs=len(c.runs),
                seeds=[r.seed for r in c.runs],
                generation=c.last_generation,
                mean_final_fitness=row["mean_final_fitness"],
                mean_ci95=row["mean_ci95"],
                best_final_fitness=row["best_final_fitness"],
                best_ci95=row["best_ci95"],
                population_nonfinite=pooled_bad,
            )
        )
    return dict(conditions=summary, files=[str(p) for p in written])
