"""Shared fixtures: the repository, the `rpgc` binary the package is compared with, and small
runs trained once per session (both by the binary and from Python)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path
from typing import List

import pytest

REPO = Path(__file__).resolve().parents[2]
SPECS = REPO / "specs"

#: A tiny STORM config: few envs, small networks, a checkpoint every update.
STORM_CONFIG = {"num_envs": 4, "hidden": [8], "checkpoint_every": 1, "rollout_len": 16}


def _find_binary() -> Path:
    given = os.environ.get("RPGC_BIN")
    if given:
        return Path(given)
    # Cargo builds into CARGO_TARGET_DIR where it is set (relative to the repository, as
    # cargo reads it there), else into the repository's target/.
    target = REPO / os.environ.get("CARGO_TARGET_DIR", "target")
    built = [target / p / "rpgc" for p in ("release", "debug")]
    found = [b for b in built if b.is_file()]
    if not found:
        pytest.fail(
            f"the tests compare the package with the `rpgc` binary, and {target} holds none: "
            "run `cargo build` at the repository root first, or set RPGC_BIN"
        )
    return max(found, key=lambda b: b.stat().st_mtime)


@pytest.fixture(scope="session")
def rpgc_bin() -> Path:
    """The `rpgc` binary built from this repository."""
    return _find_binary()


@pytest.fixture(scope="session")
def cli(rpgc_bin):
    """Run the binary; returns the completed process (stdout and stderr as text)."""

    def run(*args: str, check: bool = True, cwd: Path | None = None) -> subprocess.CompletedProcess:
        p = subprocess.run(
            [str(rpgc_bin), *map(str, args)], capture_output=True, text=True, cwd=cwd
        )
        if check and p.returncode != 0:
            raise AssertionError(f"rpgc {' '.join(map(str, args))} failed:\n{p.stderr}")
        return p

    return run


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def checkpoint_sha256(run_dir: Path) -> str:
    """SHA-256 of a run dir's checkpoint file."""
    return file_sha256(run_dir / "checkpoints" / "latest.safetensors")


def metrics_without_times(run_dir: Path) -> List[dict]:
    """The run's metrics records without their wall-clock seconds."""
    records = []
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        record = json.loads(line)
        record.pop("wall_s")
        records.append(record)
    return records


def ron_config(config: dict) -> str:
    """A RON config file of `config` (numbers, booleans and lists of numbers only)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    return "(" + ", ".join(f"{k}: {value(v)}" for k, v in config.items()) + ")\n"


@pytest.fixture(scope="session")
def storm_run(tmp_path_factory) -> Path:
    """A 2-update self-play run on STORM, trained from Python."""
    import rpgc

    out = tmp_path_factory.mktemp("storm") / "sp"
    rpgc.train(SPECS / "sp.rpg", "storm", config=STORM_CONFIG, updates=2, seed=3, out=out, progress=False)
    return out


@pytest.fixture(scope="session")
def matrix_runs(tmp_path_factory) -> dict:
    """AD-RPG and AD on matrix:demo, a few updates each, trained from Python."""
    import rpgc

    root = tmp_path_factory.mktemp("matrix")
    runs = {}
    for name in ("ad_rpg", "ad"):
        runs[name] = root / name
        rpgc.train(SPECS / f"{name}.rpg", "matrix:demo", updates=5, seed=0, out=runs[name], progress=False)
    return runs
