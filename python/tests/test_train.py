"""train and Run: bit for bit the command line's runs; errors carry codes; Ctrl-C stops at an
update boundary and the resumed run is the uninterrupted one."""

from __future__ import annotations

import _thread
import json

import pytest

import rpgc
from conftest import (
    SPECS,
    STORM_CONFIG,
    checkpoint_sha256,
    metrics_without_times,
    ron_config,
)


def record_of_the_run(run):
    """`run.json` without the command line, build commit and times, which differ between two makings of one run."""
    record = json.loads((run / "run.json").read_text())
    for key in ("command", "git_commit", "started", "ended", "resumes"):
        record.pop(key, None)
    return record


def test_a_short_train_equals_the_cli_bit_for_bit(tmp_path, cli):
    spec = SPECS / "ad_rpg.rpg"
    run = rpgc.train(spec, "matrix:demo", updates=4, seed=7, out=tmp_path / "py", progress=False)
    cli("train", spec, "--env", "matrix:demo", "--updates", 4, "--seed", 7, "--out", tmp_path / "cli", "--quiet")
    assert checkpoint_sha256(tmp_path / "py") == checkpoint_sha256(tmp_path / "cli")
    assert metrics_without_times(tmp_path / "py") == metrics_without_times(tmp_path / "cli")
    # The records agree but for where and when each run was made (the CLI's command line, the times).
    assert record_of_the_run(tmp_path / "py") == record_of_the_run(tmp_path / "cli")
    assert run.checkpoint_sha256 == rpgc.Run(tmp_path / "cli").checkpoint_sha256
    assert run.updates == 4 and run.algorithm == "ad_rpg" and run.env == "matrix:demo"


def test_a_config_dict_trains_as_the_same_ron_file(tmp_path, cli):
    spec = SPECS / "sp.rpg"
    (tmp_path / "config.ron").write_text(ron_config(STORM_CONFIG))
    rpgc.train(spec, "storm", config=STORM_CONFIG, updates=2, seed=1, out=tmp_path / "py", progress=False)
    cli(
        "train", spec, "--env", "storm", "--config", tmp_path / "config.ron", "--updates", 2,
        "--seed", 1, "--out", tmp_path / "cli", "--quiet",
    )
    assert checkpoint_sha256(tmp_path / "py") == checkpoint_sha256(tmp_path / "cli")
    from_file = rpgc.train(
        spec, "storm", config=tmp_path / "config.ron", updates=2, seed=1, out=tmp_path / "file", progress=False
    )
    assert from_file.checkpoint_sha256 == rpgc.Run(tmp_path / "cli").checkpoint_sha256


def test_a_config_dict_reads_each_value_as_the_command_line_does(tmp_path, cli):
    # A float the f32 config key rounds, a name, a list: the same run as the same --cfg flags.
    spec = SPECS / "sp.rpg"
    config = {"num_envs": 4, "hidden": [8], "ent_coef": 0.0123456789, "activation": "Tanh",
              "critic_lr": None}
    rpgc.train(spec, "matrix:demo", config=config, updates=2, out=tmp_path / "py", progress=False)
    cli(
        "train", spec, "--env", "matrix:demo", "--updates", 2, "--out", tmp_path / "cli", "--quiet",
        "--cfg", "num_envs=4", "--cfg", "hidden=[8]", "--cfg", "ent_coef=0.0123456789",
        "--cfg", "activation=Tanh",
    )
    assert checkpoint_sha256(tmp_path / "py") == checkpoint_sha256(tmp_path / "cli")
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.train(spec, "matrix:demo", config={"num_env": 4}, out=tmp_path / "a", progress=False)
    assert e.value.code == "rpgc::train::config" and "did you mean `num_envs`?" in e.value.message
    with pytest.raises(ValueError) as e:
        rpgc.train(spec, "matrix:demo", config={"activation": "not a name"}, out=tmp_path / "b", progress=False)
    assert "config['activation']" in str(e.value) or 'config["activation"]' in str(e.value)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_run_reads_metrics_summary_and_agents(matrix_runs):
    run = rpgc.Run(matrix_runs["ad_rpg"])
    assert run.agents == ["b[0]", "m[0]", "b[1]", "m[1]"]
    assert run.roles["b[0]"] == "base" and run.roles["m[0]"] == "manipulator"
    records = run.metrics(frame=False)
    assert [r["update"] for r in records] == list(range(5))
    raw = [json.loads(line) for line in (run.path / "metrics.jsonl").read_text().splitlines()]
    for record, line in zip(records, raw):
        for label, (r0, r1) in line["returns"]:
            assert (record[f"returns.{label}.seat0"], record[f"returns.{label}.seat1"]) == (r0, r1)
        for name, value in line["losses"]:
            assert record[f"losses.{name}"] == value
        # Every manipulator's influence: its step against a full Adam step, per update.
        for name in ("m[0]", "m[1]"):
            assert record[f"relative_steps.{name}"] > 0
            assert f"predicted_gains.{name}" in record and f"clipped_grad_norms.{name}" in record
    summary = run.summary()
    assert summary["updates"] == 5 and set(summary["policies"]) == set(run.agents)
    assert summary == json.loads((run.path / "summary.json").read_text())


def test_metrics_are_a_dataframe_when_pandas_is_installed(matrix_runs):
    pd = pytest.importorskip("pandas")
    frame = rpgc.Run(matrix_runs["ad"]).metrics()
    assert isinstance(frame, pd.DataFrame) and list(frame["update"]) == list(range(5))


def test_bad_inputs_raise_errors_with_codes(tmp_path):
    spec = SPECS / "sp.rpg"
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.train(spec, "matrix:demo", config={"no_such_key": 1}, out=tmp_path / "a", progress=False)
    assert e.value.code == "rpgc::train::config" and "no_such_key" in e.value.message
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.train(spec, "nowhere", out=tmp_path / "b", progress=False)
    assert e.value.code == "rpgc::env::unknown"
    broken = tmp_path / "broken.rpg"
    broken.write_text("algorithm x\nbase p\np -> (p, q) : 1\n")
    with pytest.raises(rpgc.SpecError) as e:
        rpgc.train(broken, "matrix:demo", out=tmp_path / "c", progress=False)
    assert e.value.codes and e.value.file == str(broken)
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.Run(tmp_path / "nothing")
    assert e.value.code == "rpgc::train::file"
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()


def test_ctrl_c_stops_at_an_update_boundary_and_resume_finishes_the_same_run(tmp_path, cli, monkeypatch):
    spec, total = SPECS / "ad_rpg.rpg", 60
    seen = []

    def interrupt_at_update_2(self, done, total, returns):
        seen.append(done)
        if done == 2:
            _thread.interrupt_main()

    monkeypatch.setattr(rpgc._ProgressBar, "__call__", interrupt_at_update_2)
    out = tmp_path / "py"
    with pytest.raises(KeyboardInterrupt) as e:
        rpgc.train(spec, "matrix:demo", updates=total, seed=2, out=out, progress=True)
    assert "resume=True" in str(e.value)
    stopped = rpgc.Run(out)
    assert 2 <= stopped.updates < total
    assert len(metrics_without_times(out)) == stopped.updates
    assert not (out / "summary.json").exists()
    monkeypatch.undo()
    resumed = rpgc.train(spec, "matrix:demo", updates=total, seed=2, out=out, resume=True, progress=False)
    cli("train", spec, "--env", "matrix:demo", "--updates", total, "--seed", 2, "--out", tmp_path / "cli", "--quiet")
    assert resumed.updates == total
    assert checkpoint_sha256(out) == checkpoint_sha256(tmp_path / "cli")
    assert metrics_without_times(out) == metrics_without_times(tmp_path / "cli")


def test_the_progress_callback_sees_every_update(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(rpgc._ProgressBar, "__call__", lambda self, d, t, r: seen.append((d, t, len(r))))
    rpgc.train(SPECS / "sp.rpg", "matrix:demo", updates=3, out=tmp_path / "r", progress=True)
    assert [(d, t) for d, t, _ in seen] == [(1, 3), (2, 3), (3, 3)] and all(n > 0 for *_, n in seen)


def test_force_moves_a_taken_run_dir_aside_as_the_cli_does(tmp_path):
    spec, out = SPECS / "sp.rpg", tmp_path / "r"
    first = rpgc.train(spec, "matrix:demo", updates=2, out=out, progress=False)
    sha = first.checkpoint_sha256
    with pytest.raises(rpgc.RpgcError):
        rpgc.train(spec, "matrix:demo", updates=2, out=out, progress=False)
    again = rpgc.train(spec, "matrix:demo", updates=3, out=out, progress=False, force=True)
    assert again.updates == 3
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("r.old-")]
    assert len(aside) == 1 and rpgc.Run(aside[0]).checkpoint_sha256 == sha
    with pytest.raises(ValueError):
        rpgc.train(spec, "matrix:demo", updates=3, out=out, progress=False, force=True, resume=True)
