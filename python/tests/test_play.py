"""Policy, Env and eval: probabilities over legal actions, env steps against
`rpgc env replay` of a recorded episode, cross-play rows against `rpgc eval`'s CSV."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import rpgc


def test_policy_probs_sum_to_one_over_legal_actions(storm_run):
    policy = rpgc.Run(storm_run).policy("p")
    env = rpgc.Env("storm", num_envs=6, seed=0)
    obs, legal = env.reset()
    rows = obs.reshape(-1, env.obs_dim)
    masks = np.random.default_rng(0).random((rows.shape[0], env.num_actions)) < 0.5
    masks[np.arange(rows.shape[0]), np.arange(rows.shape[0]) % env.num_actions] = True
    p = policy.probs(rows, masks)
    assert p.shape == masks.shape and p.dtype == np.float32
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-5)
    assert (p[~masks] == 0).all() and (p[masks] > 0).all()
    everything = policy.probs(rows)
    np.testing.assert_allclose(everything.sum(axis=1), 1.0, rtol=1e-5)
    # One row at a time gives the batch's rows.
    np.testing.assert_array_equal(policy.probs(rows[3], masks[3]), p[3])


def test_policy_probs_are_the_run_s_matrix_policies(matrix_runs):
    # The summary's policy tables come from the trainer; the matrix games' observation of a
    # seat is its one-hot seat index.
    run = rpgc.Run(matrix_runs["ad_rpg"])
    env = rpgc.Env("matrix:demo")
    obs, legal = env.reset()
    for agent, seats in run.summary()["policies"].items():
        p = run.policy(agent).probs(obs[0], legal[0])
        for seat, table in enumerate(seats):
            # The summary lists the actions up to the last legal one.
            np.testing.assert_allclose(p[seat, : len(table)], table, atol=1e-6)
            assert p[seat, len(table) :].sum() == 0


def test_act_picks_legal_actions_greedily_or_by_seeded_draws(storm_run):
    policy = rpgc.Policy(storm_run, "p")
    rows = rpgc.Env("storm", num_envs=8, seed=1).reset()[0].reshape(-1, policy.obs_dim)
    legal = np.zeros((rows.shape[0], policy.num_actions), dtype=bool)
    legal[:, [1, 3]] = True
    greedy = policy.act(rows, legal, greedy=True)
    p = policy.probs(rows, legal)
    np.testing.assert_array_equal(greedy, np.where(p[:, 1] >= p[:, 3], 1, 3))
    drawn = policy.act(rows, legal, seed=5)
    assert set(drawn.tolist()) <= {1, 3}
    np.testing.assert_array_equal(drawn, policy.act(rows, legal, seed=5))
    assert isinstance(policy.act(rows[0], legal[0], greedy=True), int)
    with pytest.raises(rpgc.ArgumentError):
        policy.act(rows, np.zeros_like(legal))
    with pytest.raises(rpgc.ArgumentError):
        policy.probs(rows[:, :3])
    with pytest.raises(rpgc.ArgumentError):
        rpgc.Run(storm_run).policy("nobody")


def test_env_step_matches_rpgc_env_replay_of_a_recorded_episode(storm_run, tmp_path, cli):
    seed = 4
    cli("play", storm_run, "--seed", seed, "--out", tmp_path)
    steps = json.loads((tmp_path / "episode-0.steps.json").read_text())["steps"]
    replay = cli("env", "replay", tmp_path / "episode-0.json").stdout.splitlines()
    records = [json.loads(line) for line in replay]
    assert len(records) == len(steps) + 1 and steps[-1]["done"]
    # `rpgc play --seed S` draws episode 0's env from stream 0 of S, as Env(seed=S)'s game 0.
    env = rpgc.Env("storm", num_envs=1, seed=seed)
    obs, legal = env.reset()
    np.testing.assert_array_equal(obs[0], np.array(records[0]["obs"], dtype=np.float32))
    np.testing.assert_array_equal(legal[0], np.array(records[0]["legal"]))
    for step, record in zip(steps, records[1:]):
        obs, legal, reward, done = env.step(np.array([step["actions"]]))
        assert reward[0].tolist() == record["reward"] and bool(done[0]) == record["done"]
        if not record["done"]:
            # After a done the game is reset at once: obs is the next episode's first.
            np.testing.assert_array_equal(obs[0], np.array(record["obs"], dtype=np.float32))
            np.testing.assert_array_equal(legal[0], np.array(record["legal"]))


def test_env_refuses_illegal_actions_and_unknown_names():
    env = rpgc.Env("hanabi:3x3", num_envs=2, seed=0)
    obs, legal = env.reset()
    assert obs.shape == (2, 2, env.obs_dim) and legal.shape == (2, 2, env.num_actions)
    illegal = int(np.flatnonzero(~legal[0, 0])[0])
    actions = np.array([[int(np.flatnonzero(legal[b, s])[0]) for s in range(2)] for b in range(2)])
    bad = actions.copy()
    bad[0, 0] = illegal
    with pytest.raises(rpgc.ArgumentError) as e:
        env.step(bad)
    assert e.value.code == "rpgc::env::action"
    with pytest.raises(rpgc.ArgumentError):
        env.step(actions[:1])
    obs2, legal2, reward, done = env.step(actions)
    assert reward.shape == (2, 2) and done.shape == (2,)
    assert isinstance(env.render(1), str)
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.Env("no_such_env")
    assert e.value.code == "rpgc::env::unknown"


def _csv_rows(path):
    ints, floats = {"episodes", "eval_seed"}, {"mean", "stderr", "ci_low", "ci_high"}
    with open(path, newline="") as f:
        return [
            {k: int(v) if k in ints else float(v) if k in floats else v for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


def test_eval_rows_are_the_cli_s_csv(matrix_runs, tmp_path, cli):
    runs = [matrix_runs["ad_rpg"], matrix_runs["ad"]]
    rows = rpgc.eval(runs, episodes=32, seed=3, frame=False)
    cli("eval", *runs, "--envs", 32, "--seed", 3, "--csv", tmp_path / "grid.csv")
    assert rows == _csv_rows(tmp_path / "grid.csv")
    assert {r["row_agent"] for r in rows} == {"b[0]", "b[1]"}
    assert not (matrix_runs["ad"] / "crossplay.csv").exists()
    with pytest.raises(rpgc.RpgcError) as e:
        rpgc.eval(runs, episodes=10**9)
    assert e.value.code == "rpgc::train::memory"
