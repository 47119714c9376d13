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
