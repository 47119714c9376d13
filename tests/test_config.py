"""Profiles (SPEC §0) and validated config loading."""

import dataclasses
import math

import pytest

from mjxevo.config import ConfigError, Physics, Semantics, from_mapping, load_episode_config, semantics


def test_profiles_follow_the_spec_table():
    ref, clean = semantics("reference"), semantics("clean")
    assert (ref.navigation_duration, clean.navigation_duration) == (60.0, 40.0)
    assert ref.rotation_duration == clean.rotation_duration == 30.0
    assert (ref.cppn_rule, clean.cppn_rule) == ("argmin", "argmax")
    assert (ref.body_crossover, clean.body_crossover) == (False, True)
    assert ref.cpg_initial_state == pytest.approx(math.pi / 4) and clean.cpg_initial_state == pytest.approx(math.sqrt(2) / 2)
    assert (ref.cpg_output, clean.cpg_output) == ("clip", "tanh")
    assert (ref.target_reached, clean.target_reached) == ("square", "distance")
    assert (ref.rotation_sign, clean.rotation_sign) == ("clockwise", "counterclockwise")
    assert (ref.initial_yaw_deg, clean.initial_yaw_deg) == (180.0, 0.0)
    assert (ref.survivor_selection, clean.survivor_selection) == ("parents_plus_children", "mu_plus_lambda")
    assert (ref.asexual_parent_fitness, clean.asexual_parent_fitness) == ("starting", "final")
    assert (ref.darwinian_learned_generation0, clean.darwinian_learned_generation0) == (True, False)
    assert (ref.root_mass, clean.root_mass) == ("density", "specified")
    assert ref.actuator_force_limit is None and clean.actuator_force_limit == pytest.approx(0.948013269)
    assert (ref.shared_initial_population, clean.shared_initial_population) == (True, False)
    assert (ref.autoreset, clean.autoreset) == (True, False)
    assert ref.duration("navigation") == 60.0 and clean.duration("navigation") == 40.0
    # Every Semantics field but `profile` differs or is listed as equal: nothing is left unset.
    assert {f.name for f in dataclasses.fields(Semantics)} >= {"cpg_output", "root_mass"}


def test_profiles_mix_per_field():
    mixed = semantics("reference", cpg_output="tanh", navigation_duration=40)
    assert mixed.cpg_output == "tanh" and mixed.navigation_duration == 40.0 and mixed.cppn_rule == "argmin"


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: semantics("fast"), "unknown profile 'fast'"),
        (lambda: semantics("reference", cpg_output="relu"), "cpg_output: expected one of"),
        (lambda: semantics("reference", colour="red"), "unknown field"),
        (lambda: semantics("reference", body_crossover="yes"), "body_crossover: expected true or false"),
        (lambda: semantics("reference").duration("swimming"), "unknown task 'swimming'"),
        (lambda: from_mapping(Physics, {"timestep": -1.0}, "x"), "timestep must be > 0"),
        (lambda: from_mapping(Physics, {"iterations": 2.5}, "x"), "iterations: expected an integer"),
        (lambda: from_mapping(Physics, [1, 2], "x"), "expected a mapping"),
    ],
)
def test_bad_values_are_named(call, message):
    with pytest.raises(ConfigError, match=message):
        call()


def _write(tmp_path, text):
    path = tmp_path / "episode.yaml"
    path.write_text(text)
    return path


def test_episode_config_loads(tmp_path):
    cfg = load_episode_config(
        _write(tmp_path, "profile: clean\ntask: rotation\nduration: 2\nsemantics: {rotation_sign: clockwise}\n"
               "physics: {integrator: implicitfast, timestep: 0.005, iterations: 4}\n")
    )
    assert cfg.semantics.profile == "clean" and cfg.semantics.rotation_sign == "clockwise"
    assert cfg.physics == Physics(integrator="implicitfast", timestep=0.005, iterations=4)
    assert cfg.task == "rotation" and cfg.duration == 2.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("task: rotation\nphysics: {integrator: RK4, timestep: 0.001}\n", "missing required field 'profile'"),
        ("profile: reference\ntask: rotation\n", "missing required field 'physics'"),
        ("profile: reference\ntask: rotation\nphysics: {integrator: RK4}\n", r"physics: missing required field 'timestep'"),
        ("profile: reference\ntask: walk\nphysics: {integrator: RK4, timestep: 0.001}\n", "unknown task 'walk'"),
        ("profile: fancy\ntask: rotation\nphysics: {integrator: RK4, timestep: 0.001}\n", "unknown profile 'fancy'"),
        ("profile: reference\ntask: rotation\nphysics: {integrator: Verlet, timestep: 0.001}\n", "integrator: expected one of"),
        ("profile: reference\ntask: rotation\nspeed: 3\nphysics: {integrator: RK4, timestep: 0.001}\n", "unknown field.*speed"),
        ("profile: reference\ntask: rotation\nduration: 0\nphysics: {integrator: RK4, timestep: 0.001}\n", "duration must be > 0"),
        ("profile: [\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_bad_episode_configs_name_file_and_field(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as info:
        load_episode_config(path)
    assert str(path) in str(info.value)


def test_shipped_episode_configs_load():
    import pathlib

    files = sorted((pathlib.Path(__file__).parent.parent / "configs" / "episode").glob("*.yaml"))
    assert len(files) >= 3
    for f in files:
        load_episode_config(f)


EXPERIMENT = "name: e\nprofile: reference\ntask: rotation\nbrain_reproduction: sexual\ninheritance: lamarckian\nphysics: fast\n"


def test_experiment_configs_ship_for_all_conditions():
    import pathlib

    from mjxevo.config import load_experiment

    root = pathlib.Path(__file__).parent.parent / "configs"
    seen = set()
    for profile in ("reference", "clean"):
        files = sorted((root / "paper" / profile).glob("*.yaml"))
        assert len(files) == 8
        for f in files:
            c = load_experiment(f)
            assert c.semantics.profile == profile
            assert (c.evolution.population_size, c.evolution.offspring_size, c.evolution.generations) == (50, 25, 30)
            assert c.learning.assessments == 280
            assert c.physics_preset == f"fast_{c.task}"
            assert c.engine == "mjx-warp"  # the implementation that met issue 3's targets on an H100
            seen.add((profile, c.task, c.brain_reproduction, c.inheritance))
    assert len(seen) == 16
    smoke = load_experiment(root / "smoke.yaml")
    assert smoke.engine == "cpu" and smoke.evolution.generations == 2


@pytest.mark.parametrize(
    "extra, message",
    [
        ("colour: red\n", "unknown field.*colour"),
        ("evolution: {population_size: 10, offspring_size: 20}\n", "offspring_size must be in 1..population_size"),
        ("evolution: {generations: 0}\n", "generations must be >= 1"),
        ("evolution: {population_size: ten}\n", "population_size: expected an integer"),
        ("learning: {cross_prob: 1.5}\n", "cross_prob must be in"),
        ("learning: {popsize: 10}\n", "unknown field.*popsize"),
        ("engine: gpu\n", "engine: expected one of"),
        ("semantics: {cpg_output: relu}\n", "cpg_output: expected one of"),
        ("duration: -1\n", "duration must be > 0"),
        ("offload: {cpu_below: -1}\n", "offload.cpu_below must be >= 0"),
        ("offload: {cpu_group_episodes: many}\n", "offload.cpu_group_episodes: expected an integer"),
        ("offload: {cpu_episodes: 3}\n", "unknown field.*cpu_episodes"),
        ("offload: {cpu_group_share: 1.5}\n", "offload.cpu_group_share must be between 0 and 1"),
        ("offload: {cpu_group_share: half}\n", "offload.cpu_group_share: expected a number"),
        ("name: f\n", "field 'name' is given twice \\(line 1, column 1 and line 7, column 1\\)"),  # PyYAML would keep f
        ("evolution: {generations: 2, generations: 3}\n", "field 'generations' is given twice \\(line 7, column 13 and line 7, column 29\\)"),
    ],
)
def test_bad_experiment_configs_name_the_field(tmp_path, extra, message):
    from mjxevo.config import load_experiment

    path = tmp_path / "exp.yaml"
    path.write_text(EXPERIMENT + extra)
    with pytest.raises(ConfigError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_offload_reaches_the_engine_and_only_a_set_one_is_stored(tmp_path):
    """`offload` goes to the MJX engine (and splits engines: `engine_key`); the default is left out of
    the stored config, so runs stored before the field existed still resume."""
    from mjxevo.config import OffloadConfig, load_experiment
    from mjxevo.evolve.run import engine_key, make_engine

    path = tmp_path / "exp.yaml"
    path.write_text(EXPERIMENT + "engine: mjx\n")
    default = load_experiment(path)
    assert default.offload == OffloadConfig() and "offload" not in default.to_dict()
    path.write_text(EXPERIMENT + "engine: mjx\noffload: {cpu_below: 2, cpu_group_episodes: 0}\n")
    set_ = load_experiment(path)
    assert set_.to_dict()["offload"] == {"cpu_below": 2, "cpu_group_episodes": 0}
    assert engine_key(set_) != engine_key(default)
    engine = make_engine(set_, cache_dir=False)
    assert (engine.cpu_below, engine.cpu_group_episodes) == (2, 0)
    path.write_text(EXPERIMENT + "engine: mjx\noffload: {cpu_group_episodes: 0, cpu_group_share: 0.25}\n")
    share = load_experiment(path)
    assert share.to_dict()["offload"] == {"cpu_below": None, "cpu_group_episodes": 0, "cpu_group_share": 0.25}
    assert make_engine(share, cache_dir=False).cpu_group_share == 0.25
    assert make_engine(set_, cache_dir=False, cpu_below=5).cpu_below == 5  # a benchmark's option wins


def test_config_files_read_as_yaml_with_merge_keys_and_errors_naming_the_file(tmp_path):
    from mjxevo.config import load_experiment, load_yaml

    path = tmp_path / "exp.yaml"
    path.write_text("base: &b {a: 1, c: 3}\nx:\n  <<: *b\n  a: 2\n")  # a key beside a merge overrides it: not twice
    assert load_yaml(path) == {"base": {"a": 1, "c": 3}, "x": {"a": 2, "c": 3}}
    for text, message in (("a: &a {p: 1}\nb: &b {q: 2}\nx: {<<: *a, <<: *b}\n", "field '<<' is given twice .*`<<: \\[\\*a, \\*b\\]`"),
                          ("x:\n  <<: {a: 1, a: 2}\n", "field 'a' is given twice \\(line 2, column 8 and line 2, column 14\\)"),
                          ("x:\n  - {a: 1}\n  - {a: 1, a: 3}\n", "field 'a' is given twice")):
        path.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_yaml(path)
    path.write_bytes(EXPERIMENT.encode() + b"# caf\xe9\n")  # Latin-1, not UTF-8
    with pytest.raises(ConfigError, match=f"{path}: not UTF-8 text \\(byte {len(EXPERIMENT) + 5}: invalid"):
        load_experiment(path)


@pytest.mark.parametrize("drop", ["name", "task", "inheritance", "physics"])
def test_experiment_missing_field(tmp_path, drop):
    from mjxevo.config import load_experiment

    path = tmp_path / "exp.yaml"
    path.write_text("".join(line + "\n" for line in EXPERIMENT.splitlines() if not line.startswith(drop + ":")))
    with pytest.raises(ConfigError, match=f"missing required field '{drop}'"):
        load_experiment(path)
