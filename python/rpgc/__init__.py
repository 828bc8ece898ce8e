"""rpgc — Rational Policy Gradient, as a compiler, from Python.

Adversarial multi-agent algorithms are graphs written in ``.rpg`` specs. This package checks,
compiles and rationalizes specs, trains them on the built-in environments (matrix games,
STORM, Overcooked, Hanabi), reads run dirs (metrics, summaries, policies as numpy functions),
steps environments, evaluates cross-play and runs studies — the library behind the ``rpgc``
command line, with the same results: a run trained here is bit for bit the run
``rpgc train`` makes with the same arguments.

Functions: :func:`check`, :func:`compile`, :func:`graph`, :func:`rationalize`,
:func:`train`, :func:`eval`, and :mod:`rpgc.study` (``run``, ``status``, ``report``).
Classes: :class:`Run`, :class:`Policy`, :class:`Env`. Errors: :mod:`rpgc.errors`.
"""

from __future__ import annotations

import json
import os
import random
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from .errors import ARGUMENT, ArgumentError, Diagnostic, RpgcError, SpecError

__version__ = _native.__version__

__all__ = [
    "check",
    "compile",
    "graph",
    "rationalize",
    "train",
    "eval",
    "study",
    "Run",
    "Policy",
    "Env",
    "Diagnostic",
    "RpgcError",
    "SpecError",
    "ArgumentError",
]

PathLike = Union[str, "os.PathLike[str]"]
Sets = Union[Mapping[str, float], Iterable[Tuple[str, float]], None]

#: The name diagnostics give a spec passed as text.
SOURCE_NAME = "<source>"


def _sets(sets: Sets) -> List[Tuple[str, float]]:
    """``--set NAME=VALUE`` pairs, as the native side checks them (names, finite numbers)."""
    if sets is None:
        return []
    pairs = sets.items() if isinstance(sets, Mapping) else sets
    return [(str(name).strip(), float(value)) for name, value in pairs]


def _spec(source_or_path: Any) -> Tuple[Optional[str], Optional[str]]:
    """``(path, None)`` for a spec file, ``(None, text)`` for spec text.

    A ``PathLike`` is a path; a ``str`` is a path when it is one line that names an existing
    file or ends in ``.rpg``, and spec text otherwise.
    """
    if isinstance(source_or_path, os.PathLike):
        return os.fspath(source_or_path), None
    if isinstance(source_or_path, str):
        s = source_or_path
        if "\n" not in s and (s.endswith(".rpg") or os.path.isfile(s)):
            return s, None
        return None, s
    raise TypeError(f"a spec is a path or spec text, not {type(source_or_path).__name__}")


def check(source_or_path: Any, sets: Sets = None) -> List[Diagnostic]:
    """Every problem of a spec, errors and warnings (``rpgc check``).

    Args:
        source_or_path: a ``.rpg`` file (``str`` or ``os.PathLike``) or spec text.
        sets: spec params to override, ``{"eps": 0.2}`` (``--set eps=0.2``).

    Returns:
        One :class:`~rpgc.errors.Diagnostic` per problem, in the order of
        ``rpgc check --format json``; empty for a clean spec. A spec is fine when none
        ``is_error``. An unreadable file gives one ``rpgc::input`` diagnostic.
    """
    path, source = _spec(source_or_path)
    entry = json.loads(_native.check(path, source, SOURCE_NAME, _sets(sets)))
    return [Diagnostic.from_dict(d) for d in entry["diagnostics"]]


def compile(source_or_path: Any, sets: Sets = None) -> Dict[str, Any]:
    """The training schedule a spec compiles to: the JSON of ``rpgc compile --format json``.

    Raises:
        SpecError: the spec has errors (each in ``diagnostics``).
    """
    path, source = _spec(source_or_path)
    return json.loads(_native.compile(path, source, SOURCE_NAME, _sets(sets)))


def graph(source_or_path: Any, sets: Sets = None, format: str = "json") -> Union[Dict[str, Any], str]:
    """The algorithm graph of a spec (``rpgc graph``).

    Args:
        format: ``"json"`` (nodes and edges, as a dict) or ``"dot"`` (Graphviz text).

    Raises:
        SpecError: the spec has errors.
    """
    if format not in ("json", "dot"):
        raise ArgumentError(f"format must be 'json' or 'dot', got {format!r}", ARGUMENT)
    path, source = _spec(source_or_path)
    text = _native.graph(path, source, SOURCE_NAME, _sets(sets), format == "dot")
    return text if format == "dot" else json.loads(text)


def rationalize(source_or_path: Any, eps: float = 0.1, sets: Sets = None) -> str:
    """The RPG transform of a spec, as spec text (``rpgc rationalize --eps EPS``).

    Raises:
        SpecError: the spec has errors other than irrational terms.
    """
    path, source = _spec(source_or_path)
    return _native.rationalize(path, source, SOURCE_NAME, _sets(sets), float(eps))


class _ProgressBar:
    """A progress bar fed one call per update: tqdm's (``tqdm.auto``, so notebooks get a
    widget) when tqdm is installed, else one line on stderr rewritten at most twice a
    second."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bar: Any = None
        self.plain_at = 0.0
        try:
            from tqdm.auto import tqdm  # type: ignore

            self.tqdm: Any = tqdm
        except ImportError:
            self.tqdm = None

    def __call__(self, done: int, total: int, returns: List[Tuple[str, Tuple[float, float]]]) -> None:
        note = ""
        if returns:
            label, (r0, r1) = returns[0]
            note = f"{label}: {r0:.3f} {r1:.3f}"
        if self.tqdm is not None:
            if self.bar is None:
                self.bar = self.tqdm(total=total, initial=done - 1, desc=self.label, unit="update")
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix_str(note, refresh=False)
            return
        now = time.monotonic()
        if now - self.plain_at >= 0.5 or done == total:
            self.plain_at = now
            sys.stderr.write(f"\r{self.label}: {done}/{total} {note}   ")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(
    spec: PathLike,
    env: str = "matrix:demo",
    config: Union[Mapping[str, Any], PathLike, None] = None,
    updates: Optional[int] = None,
    seed: Optional[int] = None,
    out: Optional[PathLike] = None,
    progress: bool = True,
    *,
    lookahead: Optional[int] = None,
    sets: Sets = None,
    loads: Optional[Mapping[str, str]] = None,
    resume: bool = False,
    force: bool = False,
) -> "Run":
    """Train a spec on an environment (``rpgc train``) and return its run.

    The same run as ``rpgc train SPEC --env ENV [--config FILE] --updates N --seed S
    --out DIR`` bit for bit: same checkpoint, same metrics but their wall-clock times.
    Training runs with the GIL released.

    Args:
        spec: the ``.rpg`` spec file.
        env: environment, e.g. ``"matrix:demo"``, ``"storm"``, ``"overcooked:cramped_room"``.
        config: config overrides: a dict of the keys of a RON config file (``{"num_envs":
            64, "hidden": [32, 32], "base_optimizer": "adam", "activation": "Tanh"}``), each
            value read as ``--cfg KEY=VALUE`` reads it (a ``str`` is a name; unknown keys
            are errors), or the path of a RON config file.
        updates: number of updates (``--updates``; default the env family's).
        seed: seed (``--seed``; default 0).
        out: run dir (``--out``; default ``runs/<spec>-<env>-<seed>``, or a fresh
            ``runs/<spec>-<env>-<seed>-<UTC stamp>`` where that holds a run); a fresh run
            needs it missing or empty, unless ``resume`` or ``force``.
        progress: draw a progress bar (tqdm's when installed).
        lookahead: lookahead steps (``--lookahead``).
        sets: spec params (``--set``), e.g. ``{"eps": 0.1}``.
        loads: fixed agents, ``{"victim": "runs/sp"}`` (``--load victim=runs/sp``; a value
            ``RUN_DIR:AGENT`` picks the agent).
        resume: continue the run in ``out`` from its checkpoint (``--resume``).
        force: start afresh in an ``out`` that holds something, moving it aside to
            ``OUT.old-STAMP`` first; nothing is deleted (``--force``; not with ``resume``).

    Returns:
        The :class:`Run` of the run dir.

    Raises:
        KeyboardInterrupt: Ctrl-C (or the notebook's interrupt) stopped the run at the next
            update boundary; its checkpoint and metrics up to there are written, and
            ``resume=True`` continues it exactly.
        SpecError: the spec has errors.
        RpgcError: any other problem (a bad config, env or run dir), with its ``code``.
        ValueError: both ``resume`` and ``force``.
    """
    request = _native.TrainRequest(
        os.fspath(spec),
        env,
        config=dict(config) if isinstance(config, Mapping) else None,
        config_path=None if config is None or isinstance(config, Mapping) else os.fspath(config),
        updates=updates,
        seed=seed,
        out=None if out is None else os.fspath(out),
        lookahead=lookahead,
        sets=_sets(sets),
        loads=[(str(k), str(v)) for k, v in (loads or {}).items()],
        resume=bool(resume),
        force=bool(force),
    )
    bar = _ProgressBar(f"{Path(os.fspath(spec)).stem} on {env}") if progress else None
    try:
        report = _native.train(request, bar)
    finally:
        if bar is not None:
            bar.close()
    return Run(report.dir)


def _frame(records: List[Dict[str, Any]], frame: Optional[bool]) -> Any:
    """``records``, or a pandas DataFrame of them when ``frame`` (default: when pandas is
    installed)."""
    if frame is False:
        return records
    try:
        import pandas as pd  # type: ignore
    except ImportError:
        if frame:
            raise
        return records
    return pd.DataFrame.from_records(records)


def _flat_metrics(m: Dict[str, Any]) -> Dict[str, Any]:
    """One update's metrics record with its lists of named values as columns."""
    # A published run's records keep returns, manipulator steps and policies alone.
    row: Dict[str, Any] = {"update": m["update"], "wall_s": m.get("wall_s")}
    for label, (r0, r1) in m.get("returns", []):
        row[f"returns.{label}.seat0"] = r0
        row[f"returns.{label}.seat1"] = r1
    for key in (
        "losses",
        "grad_norms",
        "entropy",
        "clipped_grad_norms",
        "step_norms",
        "relative_steps",
        "predicted_gains",
    ):
        for name, value in m.get(key, []):
            row[f"{key}.{name}"] = value
    return row


class Run:
    """A run dir: its checkpoint (verified when opened), metrics, summary and policies.

    Attributes:
        path: the run dir.
        algorithm: the spec's ``algorithm`` name.
        env: the env it was trained on.
        updates: updates done at its checkpoint.
        agents: every agent of the spec, in schedule order (manipulators too).
        roles: each agent's role (``"base"``, ``"manipulator"``, ``"fixed"``, …).
        checkpoint_sha256: the checkpoint's content hash (the same for the same run).
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(os.fspath(path))
        ck = _native.checkpoint_manifest(os.fspath(self.path))
        self.checkpoint_sha256: str = ck.sha256
        self.algorithm: str = ck.algorithm
        self.env: str = ck.env
        self.updates: int = ck.update
        self.agents: List[str] = [name for name, _ in ck.agents]
        self.roles: Dict[str, str] = dict(ck.agents)

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}: {self.algorithm} on {self.env}, {self.updates} updates)"

    def metrics(self, frame: Optional[bool] = None) -> Any:
        """One record per update of the run's metrics: ``update``, ``wall_s`` and one
        column per value, ``returns.<group>.seat0``/``seat1``, ``losses.<learner>``,
        ``grad_norms.<learner>``, ``entropy.<base>``, and for each manipulator
        ``clipped_grad_norms``, ``step_norms``, ``relative_steps`` and
        ``predicted_gains`` (``docs/training.md``, "Manipulator influence").

        Args:
            frame: a pandas DataFrame (``True``), a list of dicts (``False``), or a
                DataFrame exactly when pandas is installed (``None``).
        """
        # A published run (``rpgc study publish``) keeps its records without times
        # (``wall_s`` is ``None``), losses, gradient norms or entropies.
        raw = json.loads(_native.run_metrics(os.fspath(self.path)))
        return _frame([_flat_metrics(m) for m in raw], frame)

    def summary(self) -> Dict[str, Any]:
        """The run's summary: algorithm, env, updates, the last update's returns per group
        and, on matrix games, every agent's policy in both seats.

        Raises:
            FileNotFoundError: the run has not finished (a stopped run has no summary).
        """
        text = _native.run_summary(os.fspath(self.path))
        if text is None:
            raise FileNotFoundError(f"{self.path} has no summary: the run has not finished")
        return json.loads(text)

    def policy(self, name: str) -> "Policy":
        """The policy of agent ``name`` (one of :attr:`agents`)."""
        return Policy(self, name)


def _rows(x: Any, width: int, dtype: Any, what: str) -> Tuple[np.ndarray, bool]:
    """``x`` as a C-contiguous ``[n, width]`` array of ``dtype``, and whether it was one row."""
    a = np.asarray(x)
    single = a.ndim == 1
    a = np.ascontiguousarray(a.reshape(1, -1) if single else a, dtype=dtype)
    if a.ndim != 2 or a.shape[1] != width:
        raise ArgumentError(
            f"{what} must have shape ({width},) or (n, {width}), got {np.shape(x)}",
            ARGUMENT,
        )
    return a, single


class Policy:
    """One agent's policy network, as numpy functions of observations.

    ``obs`` is one observation (``[obs_dim]``) or a batch (``[n, obs_dim]``); ``legal`` the
    matching legal masks (``[actions]`` or ``[n, actions]``, default every action legal).
    """

    def __init__(self, run: Union[Run, PathLike], name: str) -> None:
        self.run = run if isinstance(run, Run) else Run(run)
        if name not in self.run.agents:
            raise ArgumentError(
                f"{self.run.path} has no agent `{name}` (agents: {', '.join(self.run.agents)})",
                "rpgc::python::agent",
            )
        self.name = name
        self._native = _native.Policy(os.fspath(self.run.path), name)
        self.obs_dim: int = self._native.obs_dim
        self.num_actions: int = self._native.num_actions
        self.env: str = self._native.env

    def __repr__(self) -> str:
        return f"Policy({self._native.label!r} on {self.env})"

    def _inputs(self, obs: Any, legal: Any) -> Tuple[np.ndarray, np.ndarray, bool]:
        x, single = _rows(obs, self.obs_dim, np.float32, "obs")
        if legal is None:
            mask = np.ones((x.shape[0], self.num_actions), dtype=bool)
        else:
            mask, _ = _rows(legal, self.num_actions, bool, "legal")
            if mask.shape[0] != x.shape[0]:
                raise ArgumentError(
                    f"obs has {x.shape[0]} rows, legal {mask.shape[0]}", ARGUMENT
                )
        return x, mask, single

    def probs(self, obs: Any, legal: Any = None) -> np.ndarray:
        """Action probabilities (``float32``), 0 on illegal actions, each row summing to 1;
        ``[actions]`` for one observation, ``[n, actions]`` for a batch."""
        x, mask, single = self._inputs(obs, legal)
        p = self._native.probs(x, mask)
        return p[0] if single else p

    def act(self, obs: Any, legal: Any = None, greedy: bool = False, seed: Optional[int] = None) -> Any:
        """Actions: the most probable legal one (``greedy``, lowest index on ties) or a draw
        from the policy (the same draws for the same ``seed``; fresh ones when ``None``).
        An ``int`` for one observation, an ``int64`` array for a batch."""
        x, mask, single = self._inputs(obs, legal)
        if seed is None:
            seed = random.getrandbits(64)
        a = self._native.act(x, mask, bool(greedy), int(seed))
        return int(a[0]) if single else a


class Env:
    """``num_envs`` games of one environment, stepped together; every array is numpy.

    A game that ends in a step is reset at once: ``step`` then returns the first observation
    of its next episode (with ``done`` set), as the trainer sees it.

    Attributes:
        name, obs_dim, num_actions, episode_len: the env's registry entry.
        num_envs: games.
        shaped_rewards: ``[num_envs, 2]`` shaping rewards of the last step (Overcooked;
            zeros elsewhere).
    """

    def __init__(
        self,
        name: str,
        num_envs: int = 1,
        seed: int = 0,
        options: Optional[Mapping[str, float]] = None,
    ) -> None:
        opts = {str(k): float(v) for k, v in (options or {}).items()}
        self._native = _native.Env(name, int(num_envs), int(seed), opts)
        self.spec: Dict[str, Any] = json.loads(self._native.spec_json())
        self.name: str = self.spec["name"]
        self.obs_dim: int = self.spec["obs_dim"]
        self.num_actions: int = self.spec["num_actions"]
        self.episode_len: int = self.spec["episode_len"]
        self.num_envs: int = int(num_envs)
        self.shaped_rewards = np.zeros((self.num_envs, 2), dtype=np.float32)

    def __repr__(self) -> str:
        return f"Env({self.name!r}, num_envs={self.num_envs})"

    def reset(self) -> Tuple[np.ndarray, np.ndarray]:
        """Start every game: observations ``[num_envs, 2, obs_dim]`` (``float32``) and legal
        masks ``[num_envs, 2, num_actions]`` (``bool``)."""
        self.shaped_rewards = np.zeros((self.num_envs, 2), dtype=np.float32)
        return self._native.reset()

    def step(self, actions: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Play one joint action per game, ``actions[b] = (seat 0's, seat 1's)``, each legal:
        observations, legal masks, rewards ``[num_envs, 2]`` and dones ``[num_envs]``."""
        a = np.asarray(actions)
        if a.shape == (2,) and self.num_envs == 1:
            a = a.reshape(1, 2)
        if a.ndim != 2 or a.shape != (self.num_envs, 2):
            raise ArgumentError(
                f"actions must have shape ({self.num_envs}, 2), got {a.shape}", ARGUMENT
            )
        if not np.issubdtype(a.dtype, np.integer):
            raise ArgumentError(f"actions must be integers, got {a.dtype}", ARGUMENT)
        obs, legal, reward, shaped, done = self._native.step(np.ascontiguousarray(a, dtype=np.int64))
        self.shaped_rewards = shaped
        return obs, legal, reward, done

    def render(self, index: int = 0) -> str:
        """An ASCII picture of game ``index``."""
        return self._native.render(int(index))


def eval(
    runs: Union[PathLike, Run, Sequence[Union[PathLike, Run]]],
    episodes: int = 1024,
    seed: int = 0,
    max_memory_gib: float = 8.0,
    frame: Optional[bool] = None,
) -> Any:
    """Cross-play of the kept agents (bases and fixed) of ``runs`` (``rpgc eval``).

    Every pair (each agent with itself too) plays ``episodes`` parallel episodes in both
    seatings on evaluation seed ``seed``. The rows are those of ``rpgc eval``'s CSV, with its
    columns: ``env, row_run, row_agent, col_run, col_agent, seating, metric, mean, stderr,
    ci_low, ci_high, episodes, eval_seed`` (``metric`` is ``return_row``, ``return_col`` or
    ``marked_fraction``). Nothing is written.

    Args:
        frame: a pandas DataFrame (``True``), a list of dicts (``False``), or a DataFrame
            exactly when pandas is installed (``None``).
    """
    if isinstance(runs, (str, os.PathLike, Run)):
        runs = [runs]
    dirs = [os.fspath(r.path if isinstance(r, Run) else r) for r in runs]
    rows = _native.eval(dirs, int(episodes), int(seed), float(max_memory_gib))
    return _frame(rows, frame)


from . import study  # noqa: E402  (a submodule that uses the names above)
