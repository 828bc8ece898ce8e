"""Type stubs of ``rpgc._native``, the compiled half of ``rpgc`` (use the ``rpgc`` module:
these functions take and return the raw forms its wrappers shape)."""

from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np
import numpy.typing as npt

__version__: str
ARGUMENT_CODE: str

class TrainReport:
    algorithm: str
    updates: int
    policies: Dict[str, List[List[float]]]
    dir: Path
    seconds: float
    stopped: bool

class CheckpointSummary:
    sha256: str
    algorithm: str
    env: str
    update: int
    agents: List[Tuple[str, str]]

class StudyRun:
    id: str
    wave: int
    state: str
    dir: Path

class StudyStatus:
    runs: List[StudyRun]
    report: Optional[Path]
    text: str

Sets = List[Tuple[str, float]]

def cli_main(args: List[str]) -> int:
    """Run rpgc's command line on ``args`` (program name first); returns the exit status."""

def check(path: Optional[str], source: Optional[str], name: str, sets: Sets) -> str:
    """``rpgc check --format json``'s entry of one spec, as JSON."""

def compile(path: Optional[str], source: Optional[str], name: str, sets: Sets) -> str:
    """``rpgc compile --format json``, as JSON."""

def graph(path: Optional[str], source: Optional[str], name: str, sets: Sets, dot: bool) -> str:
    """``rpgc graph --format json|dot``."""

def rationalize(path: Optional[str], source: Optional[str], name: str, sets: Sets, eps: float) -> str:
    """``rpgc rationalize --eps EPS``: the rationalized spec text."""

class TrainRequest:
    """One ``rpgc train`` request, checked where it is made: ``config`` is read key by key
    as ``--cfg KEY=VALUE`` reads its value; ``resume`` and ``force`` exclude each other."""

    def __init__(
        self,
        spec: str,
        env: str,
        *,
        config: Optional[Dict[str, Any]] = None,
        config_path: Optional[str] = None,
        updates: Optional[int] = None,
        seed: Optional[int] = None,
        out: Optional[str] = None,
        lookahead: Optional[int] = None,
        sets: Sets = ...,
        loads: List[Tuple[str, str]] = ...,
        resume: bool = False,
        force: bool = False,
    ) -> None: ...

def train(
    request: TrainRequest,
    on_update: Optional[Callable[[int, int, List[Tuple[str, Tuple[float, float]]]], None]],
) -> TrainReport:
    """Train; the run's report. Raises ``KeyboardInterrupt`` after stopping on Ctrl-C."""

def checkpoint_manifest(dir: str) -> CheckpointSummary:
    """The verified checkpoint of a run dir."""

def run_metrics(dir: str) -> str:
    """Every update's metrics record of a run dir, as a JSON array."""

def run_summary(dir: str) -> Optional[str]:
    """The summary of a run dir as JSON; ``None`` when the run has not finished."""

def eval(runs: List[str], episodes: int, seed: int, max_memory_gib: float) -> List[Dict[str, object]]:
    """``rpgc eval``'s long-format rows."""

class Env:
    """``num_envs`` games of one env, stepped together."""

    num_envs: int
    def __init__(self, name: str, num_envs: int, seed: int, options: Dict[str, float]) -> None: ...
    def spec_json(self) -> str:
        """The env's registry entry as JSON."""
    def reset(self) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
        """Observations ``[B, 2, obs_dim]`` and legal masks ``[B, 2, actions]``."""
    def step(
        self, actions: npt.NDArray[np.int64]
    ) -> Tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
    ]:
        """Observations, legal masks, rewards ``[B, 2]``, shaping rewards ``[B, 2]``, dones
        ``[B]``."""
    def render(self, index: int) -> str:
        """An ASCII picture of game ``index``."""

class Policy:
    """One agent's policy network read from a run dir."""

    label: str
    env: str
    obs_dim: int
    num_actions: int
    def __init__(self, dir: str, name: str) -> None: ...
    def probs(self, obs: npt.NDArray[np.float32], legal: npt.NDArray[np.bool_]) -> npt.NDArray[np.float32]:
        """Action probabilities ``[n, actions]``."""
    def act(
        self, obs: npt.NDArray[np.float32], legal: npt.NDArray[np.bool_], greedy: bool, seed: int
    ) -> npt.NDArray[np.int64]:
        """One action per row."""

def study_run(
    path: str, budget: str, out: Optional[str], jobs: Optional[int], retrain_stale: bool, python: str
) -> str:
    """Run a study's runs and write its report; the report's path."""

def study_status(path: str, budget: str, out: Optional[str]) -> StudyStatus:
    """Where a study stands."""

def study_report(path: str, budget: str, out: Optional[str], partial: bool = ...) -> str:
    """Write a finished study's report (or, with ``partial``, the study so far's); its path."""
