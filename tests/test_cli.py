"""The `mjxevo` command: body JSON, simulate, errors."""

import json

import numpy as np
import pytest

from mjxevo.cli import main


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_body_json_for_a_seed_and_a_file_agree(capsys, tmp_path):
    genome = tmp_path / "g.json"
    rc, out, _ = _run(capsys, "body", "--seed", "3", "--write-genome", str(genome))
    assert rc == 0
    desc = json.loads(out)
    rc, out2, _ = _run(capsys, "body", "--genome", str(genome))
    assert rc == 0 and json.loads(out2) == desc
    mods = desc["modules"]
    assert desc["num_modules"] == len(mods) <= 10
    assert mods[0]["type"] == "core" and mods[0]["parent"] is None
    for m in mods[1:]:
        assert m["type"] in ("brick", "hinge") and 0 <= m["parent"] < m["index"]
        gx, gy, gz = m["grid_position"]
        assert m["decoder_position"] == [gy, -gx, gz]
    hinges = [m["index"] for m in mods if m["type"] == "hinge"]
    assert sorted(d["module"] for d in desc["dof_order"]) == sorted(hinges)
    assert desc["num_cpg_params"] == len(hinges) + len(desc["cpg_connections"])
    for c in desc["cpg_connections"]:
        assert c["gene"] == 14 * c["row"] + c["slot"] and 1 <= c["slot"] <= 13
    assert set(desc["descriptors"]) >= {"absolute_size", "proportion", "num_bricks", "rel_num_limbs", "symmetry", "branching"}


def test_simulate_prints_fitness_and_writes_outputs(capsys, tmp_path):
    traj, xml = tmp_path / "t.npz", tmp_path / "m.xml"
    brain = tmp_path / "brain.npy"
    np.save(brain, np.random.default_rng(0).normal(size=6762))
    rc, out, err = _run(capsys, "simulate", "--seed", "3", "--brain", str(brain), "--task", "navigation",
                        "--duration", "0.6", "--integrator", "implicitfast", "--timestep", "0.002",
                        "--trajectory", str(traj), "--mjcf", str(xml))
    assert rc == 0, err
    res = json.loads(out)
    assert res["task"] == "navigation" and res["samples"] == 4 and np.isfinite(res["fitness"])
    data = np.load(traj)
    assert data["positions"].shape == (4, 3) and float(data["fitness"]) == pytest.approx(res["fitness"])
    assert "<mujoco" in xml.read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["body", "--genome", "/nonexistent/g.json"], "cannot read genome file"),
        (["simulate", "--brain", "/nonexistent.npy", "--duration", "0.2"], "cannot read brain genotype"),
    ],
)
def test_errors_exit_2_with_a_message(capsys, argv, message):
    rc, _, err = _run(capsys, *argv)
    assert rc == 2 and message in err


def test_wrong_length_brain_and_bad_genome(capsys, tmp_path):
    brain = tmp_path / "b.txt"
    brain.write_text("1 2 3\n")
    rc, _, err = _run(capsys, "simulate", "--brain", str(brain))
    assert rc == 2 and "6762" in err and str(brain) in err
    bad = tmp_path / "g.json"
    bad.write_text("not a genome")
    rc, _, err = _run(capsys, "body", "--genome", str(bad))
    assert rc == 2 and str(bad) in err


def test_argparse_rejects_unknown_task_and_profile(capsys):
    for argv in (["simulate", "--task", "swim"], ["body", "--profile", "fast"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        assert "invalid choice" in capsys.readouterr().err


def test_help_on_every_command(capsys):
    for argv in (["--help"], ["body", "--help"], ["simulate", "--help"], ["run", "--help"], ["sweep", "--help"], ["report", "--help"], ["rerun", "--help"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0
        assert "usage" in capsys.readouterr().out


def test_run_engine_override_is_recorded_and_guards_resume(capsys, tmp_path):
    """`--engine` replaces the config's engine; the stored config says which ran, so resuming with
    another engine is refused with the differing key named."""
    from pathlib import Path

    from mjxevo.store.db import ResultsDB

    smoke = (Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml").read_text()
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(smoke.replace("engine: cpu", "engine: mjx").replace("generations: 2", "generations: 1")
                   .replace("population_size: 6", "population_size: 3").replace("offspring_size: 3", "offspring_size: 1"))
    out = tmp_path / "out"
    rc, stdout, _ = _run(capsys, "run", str(cfg), "--out", str(out), "--engine", "cpu", "--quiet")
    assert rc == 0 and "best_final_fitness" in stdout
    db = ResultsDB(out / "results.sqlite")
    assert [r["config"]["engine"] for r in db.runs()] == ["cpu"]
    db.close()
    rc, _, err = _run(capsys, "run", str(cfg), "--out", str(out), "--engine", "mjx", "--resume", "--quiet")
    assert rc == 2 and "differing keys: engine" in err
    with pytest.raises(SystemExit):
        main(["sweep", str(cfg), "--engine", "gpu"])
    assert "invalid choice" in capsys.readouterr().err


def test_engine_without_its_extra_is_refused_before_anything_is_written(capsys, tmp_path, monkeypatch):
    import importlib.util
    from pathlib import Path

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "warp" else find_spec(name, *a))
    cfg = Path(__file__).resolve().parents[1] / "configs" / "paper" / "reference" / "rotation-sexual-lamarckian.yaml"
    out = tmp_path / "out"
    rc, _, err = _run(capsys, "run", str(cfg), "--out", str(out), "--quiet")
    assert rc == 2 and "mjxevo[warp]" in err and "--engine cpu" in err
    assert not out.exists()
