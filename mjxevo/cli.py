"""The `mjxevo` command."""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mjxevo.config import ENGINES, MAX_SEED, PROFILES, TASKS, ConfigError, Physics, check_seed, load_episode_config, semantics
from mjxevo.store.files import atomic_write

if TYPE_CHECKING:
    from mjxevo.sim.cpu import Episode


def _add_genome_args(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--genome", type=Path, help="a body genome file written by mjxevo (MultiNEAT JSON text)")
    src.add_argument("--seed", type=int, default=None, help="decode a random initial genome drawn with this seed (default 0)")
    p.add_argument("--profile", choices=PROFILES, default=None, help="semantics profile (SPEC §0), default reference")
    p.add_argument("--write-genome", type=Path, help="also write the genome to this file")


def _load_body(args: argparse.Namespace):
    from mjxevo.body import develop
    from mjxevo.body import genotype as body_genotype

    if args.genome is not None:
        genome = body_genotype.read_genome(args.genome)
    else:
        rng = np.random.default_rng(0 if args.seed is None else args.seed)
        genome = body_genotype.random_initial_genome(rng)
    if args.write_genome is not None:
        body_genotype.write_genome(genome, args.write_genome)
    return genome, develop(genome, _semantics(args).cppn_rule)


def _semantics(args: argparse.Namespace):
    config = getattr(args, "episode_config", None)
    if config is not None and args.profile is None:
        return config.semantics
    return semantics(args.profile or "reference")


def cmd_body(args: argparse.Namespace) -> int:
    from mjxevo.body.describe import describe_body

    _, body = _load_body(args)
    print(json.dumps(describe_body(body, _semantics(args).descriptor_grid), indent=2 if args.indent else None))
    return 0


def _load_brain(args: argparse.Namespace, layout) -> np.ndarray:
    from mjxevo.brain import genotype as brain_genotype

    if args.brain is None:
        return brain_genotype.random_genotype(np.random.default_rng(args.brain_seed))
    path: Path = args.brain
    try:
        if path.suffix == ".npy":
            g = np.load(path, allow_pickle=False)
        else:
            g = np.loadtxt(path, dtype=np.float64).reshape(-1)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: cannot read brain genotype: {e}") from None
    if g.shape != (brain_genotype.GENOTYPE_LENGTH,):
        raise ConfigError(f"{path}: brain genotype must hold {brain_genotype.GENOTYPE_LENGTH} numbers, got shape {g.shape}")
    return g.astype(np.float64)


def _write_trajectory(path: Path, episode: Episode) -> None:
    buf = io.BytesIO()
    np.savez(buf, times=episode.times, positions=episode.positions, quaternions=episode.quaternions, fitness=episode.fitness)
    atomic_write(path, buf.getvalue())


def cmd_simulate(args: argparse.Namespace) -> int:
    from mjxevo.brain import brain_layout, extract_params
    from mjxevo.model import mjcf
    from mjxevo.sim.cpu import run_episode

    config = args.episode_config = load_episode_config(args.config) if args.config is not None else None
    _, body = _load_body(args)
    sem = _semantics(args)
    physics = config.physics if config is not None else Physics()
    overrides = {k: getattr(args, k) for k in ("integrator", "timestep") if getattr(args, k) is not None}
    if args.no_self_collision:
        overrides["self_collision"] = False
    physics = dataclasses.replace(physics, **overrides)
    args.task = args.task or (config.task if config is not None else "rotation")
    if args.duration is None and config is not None:
        args.duration = config.duration
    layout = brain_layout(body)
    params = extract_params(layout, _load_brain(args, layout))
    xml = mjcf(body, sem, physics)
    if args.mjcf is not None:
        atomic_write(args.mjcf, xml)
    episode = run_episode(body, params, args.task, sem, physics, duration=args.duration, model_xml=xml)
    if args.trajectory is not None:
        _write_trajectory(args.trajectory, episode)
    result = {
        "task": args.task,
        "profile": sem.profile,
        "modules": body.num_modules,
        "hinges": body.num_hinges,
        "duration": float(episode.times[-1]),
        "samples": int(len(episode.times)),
        "fitness": float(episode.fitness),
    }
    print(json.dumps(result))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from mjxevo.config import load_experiment

    config = _with_engine(load_experiment(args.config), args.engine)
    out = args.out if args.out is not None else Path("runs") / f"{config.name}-seed{args.seed}"
    return _sweep([(config, args.seed)], out, args)


def cmd_sweep(args: argparse.Namespace) -> int:
    from mjxevo.config import load_experiment
    from mjxevo.evolve.run import parse_seeds

    configs = [_with_engine(load_experiment(c), args.engine) for c in args.configs]
    seeds = parse_seeds(args.seeds)
    out = args.out if args.out is not None else Path("runs") / "sweep"
    return _sweep([(c, s) for c in configs for s in seeds], out, args)


def _with_engine(config, engine: str | None):
    """The config with its engine replaced (--engine), e.g. the paper configs' `mjx-warp` by `cpu` on a
    machine without a GPU. The run's stored config records the engine used, so a resume with another
    engine is refused."""
    return config if engine is None else dataclasses.replace(config, engine=engine)


def _sweep(runs, out: Path, args: argparse.Namespace) -> int:
    from mjxevo.evolve.run import RunExistsError, Sweep

    try:
        sweep = Sweep(runs, out, resume=args.resume, progress=not args.quiet, verbose=args.verbose)
    except RunExistsError as e:
        raise ConfigError(str(e)) from None
    try:
        sweep.run()
    finally:
        sweep.close()
    for run in sweep.runs:
        best = max(run.population, key=lambda i: i.final_fitness if np.isfinite(i.final_fitness) else -np.inf)
        print(json.dumps({"run": run.name, "generations": run.generation + 1, "best_final_fitness": best.final_fitness, "best_individual": best.id}))
    print(f"results: {out / 'results.sqlite'}", file=sys.stderr)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from mjxevo.report import write_report
    from mjxevo.store import results_path

    out = args.out if args.out is not None else results_path(args.results[0]).parent / "report"
    if args.workers is None:
        from mjxevo.sim.cpu_pool import default_workers

        args.workers = default_workers()
    report = write_report(args.results, out, plots=not args.no_plots, rerun_best=args.rerun_best, workers=args.workers)
    for c in report["conditions"]:  # strict JSON: NaN (no band from one run) as null
        print(json.dumps({k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in c.items()}))
    print(f"report: {out} ({len(report['files'])} files)", file=sys.stderr)
    return 0


def cmd_rerun(args: argparse.Namespace) -> int:
    import yaml

    from mjxevo.model import mjcf
    from mjxevo.rerun import rerun

    r = rerun(args.results, args.run, args.individual)
    if args.trajectory is not None:
        _write_trajectory(args.trajectory, r.episode)
    if args.mjcf is not None:
        atomic_write(args.mjcf, mjcf(r.body, r.semantics, r.physics))
    if args.write_genome is not None:
        atomic_write(args.write_genome, r.individual.body_genome)  # the stored text, byte-exact
    if args.write_brain is not None:
        buf = io.BytesIO()
        np.save(buf, r.individual.brain_genotype)
        atomic_write(args.write_brain, buf.getvalue())
    if args.write_config is not None:  # an episode config (configs/episode/) for `mjxevo simulate --config`
        sem = dataclasses.asdict(r.semantics)
        episode = dict(profile=sem.pop("profile"), task=r.task, duration=r.duration, semantics=sem,
                       physics=dataclasses.asdict(r.physics))
        atomic_write(args.write_config, f"# {r.run}, individual {r.individual.individual_id} (mjxevo rerun)\n" + yaml.safe_dump(episode, sort_keys=False))
    # strict JSON: non-finite fitness as "nan", "inf" or "-inf", as ResultsDB.dump writes them
    print(json.dumps({k: (repr(v) if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.summary().items()}))
    return 0


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--verbose", action="store_true", help="report compilations")
    p.add_argument("--engine", choices=ENGINES, default=None,
                   help="override the configs' engine: mjx (MJX on JAX), mjx-warp (MJX on MuJoCo Warp, needs mjxevo[warp]; fastest on a GPU), cpu (C MuJoCo)")


def _seed(text: str) -> int:
    try:
        return check_seed(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in 0..{MAX_SEED}, got {text!r}") from None


def _count(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mjxevo", description="Evolution + learning of modular robots on MuJoCo / MJX.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("body", help="decode a body genome and print the body as JSON", description="Decode a body genome (a file or a random initial genome) and print modules, DoF order, CPG connections and descriptors as JSON.")
    _add_genome_args(p)
    p.add_argument("--indent", action="store_true", help="pretty-print the JSON")
    p.set_defaults(func=cmd_body)

    p = sub.add_parser("simulate", help="run one robot with one brain on one task on CPU MuJoCo", description="Run one episode of one robot on CPU MuJoCo (C) and print its fitness as JSON.")
    _add_genome_args(p)
    p.add_argument("--config", type=Path, help="episode config YAML (profile, task, physics; see configs/episode/)")
    p.add_argument("--task", choices=TASKS, default=None, help="task (default: the config's, else rotation)")
    brain = p.add_mutually_exclusive_group()
    brain.add_argument("--brain", type=Path, help="brain genotype: .npy or text file of 6762 numbers")
    brain.add_argument("--brain-seed", type=int, default=0, help="random N(0,1) brain genotype from this seed (default 0)")
    p.add_argument("--duration", type=float, default=None, help="episode length in s (default: the profile's for the task)")
    p.add_argument("--integrator", default=None, choices=["RK4", "Euler", "implicit", "implicitfast"], help="default: the config's, else RK4 (the reference physics)")
    p.add_argument("--timestep", type=float, default=None, help="physics timestep in s (default: the config's, else 0.0005)")
    p.add_argument("--no-self-collision", action="store_true", help="robot-floor contacts only")
    p.add_argument("--trajectory", type=Path, help="write the 5 Hz trajectory (.npz: times, positions, quaternions, fitness)")
    p.add_argument("--mjcf", type=Path, help="write the robot's MJCF to this file")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("run", help="one evolution + learning run", description="Run one experiment (a config of configs/) with one seed; results go to OUT/results.sqlite, checkpoints to OUT/checkpoints/.")
    p.add_argument("config", type=Path, help="experiment YAML, e.g. configs/smoke.yaml or configs/paper/reference/rotation-sexual-lamarckian.yaml")
    p.add_argument("--seed", type=_seed, default=0, help=f"run seed, 0..{MAX_SEED} (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/<name>-seed<N>)")
    _add_run_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="many runs in one process, sharing the engine's batches", description="Run every config with every seed in one process; all newborns of all runs learn in the same engine calls.")
    p.add_argument("configs", type=Path, nargs="+", help="experiment YAML files")
    p.add_argument("--seeds", default="0", help="seeds, e.g. 0-9 or 0,2,4 (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/sweep)")
    _add_run_args(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="the paper's figures and CSV tables from results files", description="Average each condition's runs (config name, all seeds) over generations with 95 % bands (±1.96 SE over runs), box the last generation's population, draw the navigation runs' best paths (or rerun a condition's best robots for them, --rerun-best); test each pair of one task's conditions on it (Welch, Mann-Whitney); write fitness_by_generation.csv, population.csv, last_generation_tests.csv and PNG figures to OUT, and print the last generation per condition as JSON.")
    p.add_argument("results", type=Path, nargs="+", help="results.sqlite files, or the run/sweep folders holding them")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: report/ beside the first results file)")
    p.add_argument("--no-plots", action="store_true", help="CSV tables only")
    p.add_argument("--rerun-best", type=_count(0), default=0, metavar="K",
                   help="rerun each navigation condition's K best robots of its last generation on C MuJoCo (the paper: 10) and "
                        "draw and save (trajectories_<condition>.npy: K x 2 x samples) their paths, instead of drawing each "
                        "run's stored best path (default 0)")
    p.add_argument("--workers", type=_count(1), default=None, help="processes for --rerun-best (default: the cores this process may use, at most 32)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("rerun", help="rerun a stored robot on CPU MuJoCo and compare with its stored fitness", description="Rerun one robot of a results file (default: the run's best by final fitness) with its learned brain for one episode on C MuJoCo, with the run's task, semantics, physics and episode length; print the stored and the rerun fitness (and, for a generation's best, the largest difference from its stored trajectory) as JSON; can write the genome, brain and episode config for mjxevo simulate.")
    p.add_argument("results", type=Path, help="a results.sqlite file, or the run/sweep folder holding it")
    p.add_argument("--run", default=None, help="the run's name, e.g. smoke/seed0 (needed when the file holds several)")
    p.add_argument("--individual", type=int, default=None, help="individual_id (default: the run's best by final fitness)")
    p.add_argument("--trajectory", type=Path, help="write the 5 Hz trajectory (.npz: times, positions, quaternions, fitness)")
    p.add_argument("--mjcf", type=Path, help="write the robot's MJCF to this file")
    p.add_argument("--write-genome", type=Path, help="write the body genome to this file (for mjxevo body/simulate --genome)")
    p.add_argument("--write-brain", type=Path, help="write the learned brain genotype to this .npy file (for mjxevo simulate --brain)")
    p.add_argument("--write-config", type=Path, help="write the run's episode settings as an episode config (for mjxevo simulate --config)")
    p.set_defaults(func=cmd_rerun)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ValueError, OSError) as e:
        print(f"mjxevo {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
