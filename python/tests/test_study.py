"""rpgc.study: status, run (each run a `python -m rpgc train` process) and report; the runs
are those `rpgc train` makes with the arguments the study records."""

from __future__ import annotations

import json

import pytest

import rpgc
import rpgc.study
from conftest import SPECS, checkpoint_sha256


@pytest.fixture
def study_file(tmp_path):
    path = tmp_path / "tiny.ron"
    path.write_text(
        f"""Study(
    title: "tiny",
    env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: 2, episodes: 16, config: {{"num_envs": 8, "hidden": [8]}})}},
    runs: [Group(name: "sp", spec: "{SPECS / 'sp.rpg'}", seeds: [0, 1])],
    evaluations: [Within(name: "xp", groups: ["sp"], row: "p", col: "p")],
)
"""
    )
    return path


def test_a_study_runs_reports_and_says_where_it_stands(study_file, tmp_path, cli):
    out = tmp_path / "out"
    before = rpgc.study.status(study_file, "smoke", out=out)
    assert [r["state"] for r in before["runs"]] == ["not_started", "not_started"]
    assert before["report"] is None and "not started" in before["text"]
    report = rpgc.study.run(study_file, "smoke", jobs=1, out=out)
    after = rpgc.study.status(study_file, "smoke", out=out)
    assert [r["state"] for r in after["runs"]] == ["done", "done"]
    assert after["report"] == report and (tmp_path / "out" / "report.md").is_file()
    assert rpgc.study.report(study_file, "smoke", out=out) == report
    # Each run is the one `rpgc train` makes with the arguments the study recorded.
    first = after["runs"][0]["dir"]
    args = json.loads(open(f"{first}/study-done.json").read())["args"]
    args[args.index("--out") + 1] = str(tmp_path / "again")
    cli(*args)
    assert checkpoint_sha256(tmp_path / "again") == checkpoint_sha256(tmp_path / "out" / first.split("/out/")[1])


def test_a_bad_study_file_is_an_error_with_a_code(tmp_path):
    path = tmp_path / "bad.ron"
    path.write_text('Study(title: "t", env: "matrix:demo", budgets: {}, runs: [], nonsense: 1)')
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.study.status(path, "smoke")
    assert e.value.code == "rpgc::study::file"


def test_a_published_run_reads_like_a_run(study_file, tmp_path, cli):
    out, published = tmp_path / "out", tmp_path / "published"
    rpgc.study.run(study_file, "smoke", jobs=1, out=out)
    cli("study", "publish", study_file, "--budget", "smoke", "--out", out, "--to", published)
    run, slim = rpgc.Run(out / "runs" / "sp-s0"), rpgc.Run(published / "runs" / "sp-s0")
    # The same agents, from the checkpoint the published policies name as their source.
    assert (slim.agents, slim.updates) == (run.agents, run.updates)
    assert slim.checkpoint_sha256 == run.checkpoint_sha256
    full, kept = run.metrics(frame=False), slim.metrics(frame=False)
    assert [r["update"] for r in kept] == [r["update"] for r in full] == [0, 1]
    for a, b in zip(full, kept):
        returns = {k: v for k, v in a.items() if k.startswith("returns.")}
        assert returns and {k: b[k] for k in returns} == returns and b["wall_s"] is None
    assert slim.summary() == run.summary()
