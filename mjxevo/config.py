"""Configuration: semantics profiles (SPEC §0), physics settings, and validated YAML loading.

Every row of SPEC §0's table is a named field of `Semantics`; a profile only sets their defaults, so a
user can mix (`semantics("reference", cpg_output="tanh")`). Static shapes live here, never in traced
values.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

PROFILES = ("reference", "clean")
TASKS = ("navigation", "rotation")


class ConfigError(ValueError):
    """A configuration is malformed; the message names the file and field."""


@dataclasses.dataclass(frozen=True)
class Semantics:
    """The switches of SPEC §0, one field per row that differs between the profiles."""

    profile: Literal["reference", "clean"] = "reference"
    navigation_duration: float = 60.0  # row 1 (s)
    rotation_duration: float = 30.0  # row 2 (s)
    cppn_rule: Literal["argmin", "argmax"] = "argmin"  # row 3
    body_crossover: bool = False  # row 4: False = child body is a copy of parent 1
    cpg_initial_state: float = math.pi / 4  # row 5
    cpg_output: Literal["clip", "tanh"] = "clip"  # row 6
    target_reached: Literal["square", "distance"] = "square"  # row 8
    rotation_sign: Literal["clockwise", "counterclockwise"] = "clockwise"  # row 9
    initial_yaw_deg: float = 180.0  # row 10
    survivor_selection: Literal["parents_plus_children", "mu_plus_lambda"] = "parents_plus_children"  # row 11
    asexual_parent_fitness: Literal["starting", "final"] = "starting"  # row 12
    darwinian_learned_generation0: bool = True  # row 13
    root_mass: Literal["density", "specified"] = "density"  # row 15
    actuator_force_limit: float | None = None  # row 16 (N m); None = unlimited
    shared_initial_population: bool = True  # row 18
    autoreset: bool = True  # a diverged CPU episode carries on after MuJoCo's reset (README, row 20a)
    descriptor_grid: Literal["to_grid", "grid_position"] = "to_grid"  # README, row 20b

    def duration(self, task: str) -> float:
        check_task(task)
        return self.navigation_duration if task == "navigation" else self.rotation_duration


_CLEAN = dict(
    profile="clean",
    navigation_duration=40.0,
    cppn_rule="argmax",
    body_crossover=True,
    cpg_initial_state=math.sqrt(2) / 2,
    cpg_output="tanh",
    target_reached="distance",
    rotation_sign="counterclockwise",
    initial_yaw_deg=0.0,
    survivor_selection="mu_plus_lambda",
    asexual_parent_fitness="final",
    darwinian_learned_generation0=False,
    root_mass="specified",
    actuator_force_limit=0.948013269,
    shared_initial_population=False,
    autoreset=False,
    descriptor_grid="grid_position",
)


def semantics(profile: str = "reference", **overrides: Any) -> Semantics:
    """The semantics of a named profile, with optional per-field overrides."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; expected one of {', '.join(PROFILES)}")
    base = Semantics() if profile == "reference" else Semantics(**_CLEAN)  # type: ignore[arg-type]
    if overrides:
        base = from_mapping(Semantics, {**dataclasses.asdict(base), **overrides}, "semantics")
    return base


def check_task(task: str) -> str:
    if task not in TASKS:
        raise ConfigError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    return task


@dataclasses.dataclass(frozen=True)
class Physics:
    """MuJoCo solver settings. The default is the `reference` physics of the published runs (SPEC §1.6)."""

    integrator: Literal["RK4", "Euler", "implicit", "implicitfast"] = "RK4"
    timestep: float = 0.0005
    solver: Literal["Newton", "CG", "PGS"] = "Newton"
    iterations: int = 100
    ls_iterations: int = 50
    tolerance: float = 1e-8
    cone: Literal["pyramidal", "elliptic"] = "pyramidal"
    self_collision: bool = True  # robot geoms of different, non-adjacent bodies collide (SPEC §1.5)
    # MJX-only contact caps (MJCF custom numerics; C MuJoCo ignores them). None = no cap.
    max_contact_points: int | None = None
    max_geom_pairs: int | None = None

    def __post_init__(self) -> None:
        if not self.timestep > 0:
            raise ConfigError(f"physics.timestep must be > 0, got {self.timestep}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise ConfigError("physics.iterations and physics.ls_iterations must be >= 1")
        for name in ("max_contact_points", "max_geom_pairs"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ConfigError(f"physics.{name} must be >= 1 or null, got {value}")


REFERENCE_PHYSICS = Physics()

# Named physics settings. `reference` is the published runs' physics; the others are candidates of
# the fidelity study (benchmarks/fidelity.py), whose results chose `fast` (see README).
PHYSICS_PRESETS: dict[str, Physics] = {
    "reference": REFERENCE_PHYSICS,
    "implicit2ms": Physics(integrator="implicitfast", timestep=0.002, iterations=4, ls_iterations=4),
    "implicit5ms": Physics(integrator="implicitfast", timestep=0.005, iterations=4, ls_iterations=4),
    "implicit2ms_floor": Physics(integrator="implicitfast", timestep=0.002, iterations=4, ls_iterations=4, self_collision=False),
    "implicit5ms_floor": Physics(integrator="implicitfast", timestep=0.005, iterations=4, ls_iterations=4, self_collision=False),
    "implicit3ms_floor": Physics(integrator="implicitfast", timestep=0.003, iterations=4, ls_iterations=4, self_collision=False),
    "implicit4ms_floor": Physics(integrator="implicitfast", timestep=0.004, iterations=4, ls_iterations=4, self_collision=False),
    "implicit1ms_floor": Physics(integrator="implicitfast", timestep=0.001, iterations=4, ls_iterations=4, self_collision=False),
    "implicit2ms_floor_it10": Physics(integrator="implicitfast", timestep=0.002, iterations=10, ls_iterations=10, self_collision=False),
    "implicit05ms_full": Physics(integrator="implicitfast", timestep=0.0005),
    "implicit05ms_floor": Physics(integrator="implicitfast", timestep=0.0005, iterations=4, ls_iterations=4, self_collision=False),
    "implicit067ms_floor": Physics(integrator="implicitfast", timestep=0.2 / 300, iterations=4, ls_iterations=4, self_collision=False),
    "implicit1ms_floor_it10": Physics(integrator="implicitfast", timestep=0.001, iterations=10, ls_iterations=10, self_collision=False),
    "implicit15ms_floor_it10": Physics(integrator="implicitfast", timestep=0.0015, iterations=10, ls_iterations=10, self_collision=False),
    "implicit08ms_floor": Physics(integrator="implicitfast", timestep=0.0008, iterations=4, ls_iterations=4, self_collision=False),
    "implicit2ms_floor_it20": Physics(integrator="implicitfast", timestep=0.002, iterations=20, ls_iterations=20, self_collision=False),
    "rk4_2ms_floor": Physics(integrator="RK4", timestep=0.002, iterations=4, ls_iterations=4, self_collision=False),
    # Session 23: which of implicit05ms_full's differences from implicit05ms_floor (self-collision,
    # the Newton cap, the line-search cap) moves navigation's Spearman; the cap does (README).
    "implicit05ms": Physics(integrator="implicitfast", timestep=0.0005, iterations=4, ls_iterations=4),
    "implicit05ms_floor_it100": Physics(integrator="implicitfast", timestep=0.0005, self_collision=False),
    "implicit1ms": Physics(integrator="implicitfast", timestep=0.001, iterations=4, ls_iterations=4),
    "implicit1ms_full": Physics(integrator="implicitfast", timestep=0.001),
    "implicit08ms_floor_it100": Physics(integrator="implicitfast", timestep=0.0008, self_collision=False),
    # The reference with a 100x tighter solver tolerance: how far chaos alone moves the ranks (0.973, README).
    "reference_tol1e-10": Physics(tolerance=1e-10),
    "implicit5ms_floor_it100": Physics(integrator="implicitfast", timestep=0.005, self_collision=False),
    "implicit4ms_floor_it100": Physics(integrator="implicitfast", timestep=0.004, self_collision=False),
    "implicit05ms_floor_ls10": Physics(integrator="implicitfast", timestep=0.0005, iterations=4, ls_iterations=10, self_collision=False),
    "implicit05ms_floor_it10_ls4": Physics(integrator="implicitfast", timestep=0.0005, iterations=10, ls_iterations=4, self_collision=False),
    "implicit05ms_floor_it10": Physics(integrator="implicitfast", timestep=0.0005, iterations=10, ls_iterations=10, self_collision=False),
    "implicit5ms_floor_mcp12": Physics(integrator="implicitfast", timestep=0.005, iterations=4, ls_iterations=4, self_collision=False, max_contact_points=12),
}
# MJX keeps the FAST_CONTACT_CAP deepest robot-floor contacts (of 4 per box, most of them far from the
# floor): exact while at most that many are active; benchmarks/contacts.py saw at most 40 (rotation,
# 750k steps) and 6.4x faster steps on an H100 (benchmarks/results/gpu_contact_cap_h100.json). Flat
# 9-hinge bodies exceed it (82-84 at rest, README); MuJoCo Warp ignores it (engine.MAX_FLOOR_CONTACTS).
FAST_CONTACT_CAP = 64
PHYSICS_PRESETS["implicit4ms_floor_mcp64"] = dataclasses.replace(PHYSICS_PRESETS["implicit4ms_floor"], max_contact_points=FAST_CONTACT_CAP)
PHYSICS_PRESETS["implicit1ms_floor_mcp64"] = dataclasses.replace(PHYSICS_PRESETS["implicit1ms_floor"], max_contact_points=FAST_CONTACT_CAP)
PHYSICS_PRESETS["implicit05ms_floor_mcp64"] = dataclasses.replace(PHYSICS_PRESETS["implicit05ms_floor"], max_contact_points=FAST_CONTACT_CAP)
PHYSICS_PRESETS["implicit05ms_floor_it10_mcp64"] = dataclasses.replace(PHYSICS_PRESETS["implicit05ms_floor_it10"], max_contact_points=FAST_CONTACT_CAP)
# Session 27: a looser solver tolerance at navigation's 0.5 ms. A round's step costs as many Newton
# iterations as its slowest episode needs (MuJoCo Warp's solver loop), and bodies with more contacts
# step slower; fewer iterations would shorten every step, if the ranks hold (README).
PHYSICS_PRESETS.update({f"implicit05ms_floor_mcp64_tol{t}": dataclasses.replace(PHYSICS_PRESETS["implicit05ms_floor_mcp64"], tolerance=float(t))
                        for t in ("1e-6", "1e-5", "1e-4")})
# The fast defaults, per task, chosen by the fidelity study (README, benchmarks/results/fidelity_*.json):
# fitness keeps Spearman >= 0.9 against the reference on 800 random body/brain pairs (C MuJoCo,
# which has no cap; tests/test_fidelity.py), with the lossless contact cap above. Navigation (60 s,
# steering) is far more sensitive than rotation: its 1 ms passed on the first 200 pairs (0.901) but
# not on 400 (0.890) or 800 (0.898); of 0.5-2 ms only 0.5 ms passes (0.918 on 400, 0.921 on 800).
# Rotation keeps 4 ms (0.929 on 800); 5 ms fails on 200 and 800 (0.880, 0.899). A Newton cap of 10
# instead of 4 gives navigation 0.934 on 800 (interval [0.909, 0.954]), not established as better
# than 0.921, at an estimated +7 % a GPU step: implicit05ms_floor_it10_mcp64, not the default (README).
PHYSICS_PRESETS["fast_rotation"] = PHYSICS_PRESETS["implicit4ms_floor_mcp64"]
PHYSICS_PRESETS["fast_navigation"] = PHYSICS_PRESETS["implicit05ms_floor_mcp64"]


def fast_physics(task: str) -> Physics:
    """`physics: fast` in a config: the task's fast default."""
    return PHYSICS_PRESETS[f"fast_{check_task(task)}"]

CONTROL_PERIOD = 0.2  # s: 5 Hz control and sampling (SPEC §1.7)
RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # an experiment's `name`
# A run's seed keys its JAX PRNG (32-bit without jax_enable_x64: larger seeds would alias smaller ones).
MAX_SEED = 2**32 - 1


def check_seed(seed: Any) -> int:
    """A run seed: an integer in 0..MAX_SEED."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be an integer in 0..{MAX_SEED}, got {seed!r}")
    return int(seed)


# --- validated loading ----------------------------------------------------------------------------
def from_mapping(cls: type, data: Any, where: str, required: tuple[str, ...] = ()) -> Any:
    """Build dataclass `cls` from a mapping, rejecting unknown fields and wrong types by name.

    Fields without a default, and those named in `required`, must be present.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; known: {', '.join(fields)}")
    values = {}
    for name, f in fields.items():
        if name not in data:
            if name in required or (f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING):
                raise ConfigError(f"{where}: missing required field {name!r}")
            continue
        values[name] = _coerce(hints[name], data[name], f"{where}.{name}")
    try:
        return cls(**values)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, where)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: expected one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        (item,) = typing.get_args(tp)[:1]
        return tuple(_coerce(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    return value


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that rejects a key given twice in one mapping (PyYAML keeps the last silently,
    so a field set twice would quietly drop one of the settings)."""


class _DuplicateKey(yaml.YAMLError):
    pass


def _unique_keys(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> None:
    first: dict[Any, yaml.Mark] = {}
    for key_node, value_node in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # `<<:` merges; keys given beside it override, as YAML says
            key = "<<"
            merged = value_node.value if isinstance(value_node, yaml.SequenceNode) else [value_node]
            for sub in merged:  # a mapping written inline here is merged without passing the constructor
                if isinstance(sub, yaml.MappingNode):
                    _unique_keys(loader, sub)
        else:
            key = loader.construct_object(key_node, deep=True)
        try:
            seen = key in first
        except TypeError:  # an unhashable key: construct_mapping says so
            continue
        if seen:
            a, b = first[key], key_node.start_mark
            hint = " (merge several with `<<: [*a, *b]`)" if key == "<<" else ""
            raise _DuplicateKey(f"field {key!r} is given twice (line {a.line + 1}, column {a.column + 1} and "
                                f"line {b.line + 1}, column {b.column + 1}){hint}")
        first[key] = key_node.start_mark


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    _unique_keys(loader, node)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, naming the file in every error; a key given twice in a mapping is an error."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start}: {e.reason})") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except _DuplicateKey as e:
        raise ConfigError(f"{path}: {e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """One simulated episode: what `mjxevo simulate --config FILE` reads.

    YAML fields: `profile`, `task` and `physics` (with at least `integrator` and `timestep`) are
    required; `duration` (s, default: the profile's for the task) and `semantics` (per-field overrides
    of the profile) are optional.
    """

    semantics: Semantics
    physics: Physics
    task: str
    duration: float | None = None


def load_episode_config(path: str | Path) -> EpisodeConfig:
    data = load_yaml(path)
    where = str(path)
    known = {"profile", "task", "duration", "semantics", "physics"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    for name in ("profile", "task", "physics"):
        if name not in data:
            raise ConfigError(f"{where}: missing required field {name!r}")
    profile = _coerce(str, data["profile"], f"{where}: profile")
    task = _coerce(str, data["task"], f"{where}: task")
    try:
        check_task(task)
        overrides = data.get("semantics") or {}
        if not isinstance(overrides, Mapping):
            raise ConfigError("semantics: expected a mapping of overrides")
        if "profile" in overrides:
            raise ConfigError("semantics.profile: set the profile at the top level")
        sem = semantics(profile, **overrides)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    physics = from_mapping(Physics, data["physics"], f"{where}: physics", required=("integrator", "timestep"))
    duration = data.get("duration")
    if duration is not None:
        duration = _coerce(float, duration, f"{where}: duration")
        if duration <= 0:
            raise ConfigError(f"{where}: duration must be > 0, got {duration}")
    return EpisodeConfig(sem, physics, task, duration)


# --- experiments (evolution + learning) ------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EvolutionConfig:
    """SPEC §4.1: 50 + 25 robots, 30 generations counting generation 0."""

    population_size: int = 50
    offspring_size: int = 25
    generations: int = 30

    def __post_init__(self) -> None:
        if self.population_size < 2:
            raise ConfigError(f"evolution.population_size must be >= 2, got {self.population_size}")
        if not 1 <= self.offspring_size <= self.population_size:
            raise ConfigError(f"evolution.offspring_size must be in 1..population_size ({self.population_size}), got {self.offspring_size}")
        if self.generations < 1:
            raise ConfigError(f"evolution.generations must be >= 1, got {self.generations}")


@dataclasses.dataclass(frozen=True)
class LearningConfig:
    """RevDE (SPEC §5): 10 + 9 x 30 = 280 assessments per robot."""

    population_size: int = 10
    generations: int = 10
    scaling: float = 0.5
    cross_prob: float = 0.9
    init_sigma: float = 0.5

    def __post_init__(self) -> None:
        if self.population_size < 2:
            raise ConfigError(f"learning.population_size must be >= 2, got {self.population_size}")
        if self.generations < 1:
            raise ConfigError(f"learning.generations must be >= 1, got {self.generations}")
        if not 0.0 <= self.cross_prob <= 1.0:
            raise ConfigError(f"learning.cross_prob must be in [0, 1], got {self.cross_prob}")
        if self.init_sigma < 0:
            raise ConfigError(f"learning.init_sigma must be >= 0, got {self.init_sigma}")

    @property
    def assessments(self) -> int:
        return self.population_size + (self.generations - 1) * 3 * self.population_size


@dataclasses.dataclass(frozen=True)
class OffloadConfig:
    """Which template groups of an MJX engine call run on C MuJoCo workers instead (`Engine.offloaded`);
    None keeps the engine's default for the backend (GPU: 4, 1,536 and 0.1; CPU: 0, 0 and 0). Ignored
    by `engine: cpu`. Set `cpu_below` and `cpu_group_episodes` to 0 on a GPU machine with few cores
    (0 `cpu_group_episodes` ignores the share)."""

    cpu_below: int | None = None  # groups of fewer bodies
    cpu_group_episodes: int | None = None  # then the groups but the largest, up to this many episodes
    cpu_group_share: float | None = None  # ... or this share of the call's episodes, if more

    def __post_init__(self) -> None:
        for name in ("cpu_below", "cpu_group_episodes"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigError(f"offload.{name} must be >= 0, got {value}")
        if self.cpu_group_share is not None and not 0.0 <= self.cpu_group_share <= 1.0:
            raise ConfigError(f"offload.cpu_group_share must be between 0 and 1, got {self.cpu_group_share}")

    def engine_options(self) -> dict[str, int | float]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """One paper condition: task x brain reproduction x inheritance, under a semantics profile."""

    name: str
    task: Literal["navigation", "rotation"]
    brain_reproduction: Literal["asexual", "sexual"]
    inheritance: Literal["darwinian", "lamarckian"]
    semantics: Semantics
    physics: Physics
    physics_preset: str | None = None
    evolution: EvolutionConfig = EvolutionConfig()
    learning: LearningConfig = LearningConfig()
    duration: float | None = None  # episode seconds; None = the profile's for the task
    engine: Literal["mjx", "mjx-warp", "cpu"] = "mjx"  # mjx-warp: MJX on MuJoCo Warp (needs mjxevo[warp])
    shared_seed: int = 42  # seed of the shared initial population (SPEC §4.2, row 18)
    offload: OffloadConfig = OffloadConfig()

    @property
    def episode_duration(self) -> float:
        return self.duration if self.duration is not None else self.semantics.duration(self.task)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if self.offload == OffloadConfig():  # the default is not stored: runs made before the field resume
            del d["offload"]
        elif self.offload.cpu_group_share is None:  # likewise for this later field (session 30)
            del d["offload"]["cpu_group_share"]
        return d


_EXPERIMENT_FIELDS = {
    "name": (str, True),
    "profile": (str, True),
    "task": (str, True),
    "brain_reproduction": (str, True),
    "inheritance": (str, True),
    "physics": (object, True),
    "semantics": (dict, False),
    "evolution": (dict, False),
    "learning": (dict, False),
    "duration": (float, False),
    "engine": (str, False),
    "shared_seed": (int, False),
    "offload": (dict, False),
}


def experiment_from_mapping(data: Mapping[str, Any], where: str) -> ExperimentConfig:
    """Validate an experiment mapping (as read from YAML); every error names `where` and the field."""
    unknown = sorted(set(data) - set(_EXPERIMENT_FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; known: {', '.join(_EXPERIMENT_FIELDS)}")
    for name, (_, required) in _EXPERIMENT_FIELDS.items():
        if required and name not in data:
            raise ConfigError(f"{where}: missing required field {name!r}")
    try:
        overrides = data.get("semantics") or {}
        if not isinstance(overrides, Mapping):
            raise ConfigError("semantics: expected a mapping of overrides")
        if "profile" in overrides:
            raise ConfigError("semantics.profile: set the profile at the top level")
        sem = semantics(_coerce(str, data["profile"], "profile"), **overrides)
        physics_spec = data["physics"]
        preset = None
        if physics_spec == "fast":
            task_name = data["task"] if data["task"] in TASKS else "rotation"
            preset, physics = f"fast_{task_name}", fast_physics(task_name)
        elif isinstance(physics_spec, str):
            if physics_spec not in PHYSICS_PRESETS:
                raise ConfigError(f"physics: unknown preset {physics_spec!r}; expected a mapping, 'fast' or one of {', '.join(sorted(PHYSICS_PRESETS))}")
            preset, physics = physics_spec, PHYSICS_PRESETS[physics_spec]
        else:
            physics = from_mapping(Physics, physics_spec, "physics", required=("integrator", "timestep"))
        duration = data.get("duration")
        if duration is not None:
            duration = _coerce(float, duration, "duration")
            if duration <= 0:
                raise ConfigError(f"duration must be > 0, got {duration}")
        name = _coerce(str, data["name"], "name")
        if not RUN_NAME.fullmatch(name):
            # the name keys the run in the results database and names its checkpoint folder
            raise ConfigError(f"name must be letters, digits, '_', '.' or '-' (starting with a letter or digit), got {name!r}")
        return ExperimentConfig(
            name=name,
            task=_coerce(typing.get_type_hints(ExperimentConfig)["task"], data["task"], "task"),
            brain_reproduction=_coerce(typing.get_type_hints(ExperimentConfig)["brain_reproduction"], data["brain_reproduction"], "brain_reproduction"),
            inheritance=_coerce(typing.get_type_hints(ExperimentConfig)["inheritance"], data["inheritance"], "inheritance"),
            semantics=sem,
            physics=physics,
            physics_preset=preset,
            evolution=from_mapping(EvolutionConfig, data.get("evolution") or {}, "evolution"),
            learning=from_mapping(LearningConfig, data.get("learning") or {}, "learning"),
            duration=duration,
            engine=_coerce(typing.get_type_hints(ExperimentConfig)["engine"], data.get("engine", "mjx"), "engine"),
            shared_seed=_coerce(int, data.get("shared_seed", 42), "shared_seed"),
            offload=from_mapping(OffloadConfig, data.get("offload") or {}, "offload"),
        )
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


ENGINES: tuple[str, ...] = typing.get_args(typing.get_type_hints(ExperimentConfig)["engine"])


def load_experiment(path: str | Path) -> ExperimentConfig:
    return experiment_from_mapping(load_yaml(path), str(path))
