#!/usr/bin/env bash
# CI for the Python package (python/): a fresh venv, the package installed with the README's
# one command, its lints, its tests against the `rpgc` binary `cargo test` built, and the demo
# notebook executed at tiny budgets (examples/notebooks/demo.ipynb). Run from .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=$(mktemp -d)/venv
python3 -m venv "$venv"
# shellcheck disable=SC1091
. "$venv/bin/activate"
pip install --quiet --disable-pip-version-check maturin pytest nbclient ipykernel matplotlib numpy
pip install --quiet --disable-pip-version-check ./python
# Cargo's target dir: CARGO_TARGET_DIR where it is set (one target dir shared by several
# checkouts), made absolute since the steps below run from other folders; else ./target.
target=$(realpath -m "${CARGO_TARGET_DIR:-target}")
# The binding's lints share the repository's target dir, so the check builds of the library
# and its dependencies that `cargo clippy` made are reused rather than built again.
(cd python && cargo fmt -- --check && CARGO_TARGET_DIR="$target" cargo clippy --locked --all-targets -- -D warnings)
# The test profile is the one `cargo test` built the binary with: after it, no rebuild.
CARGO_TARGET_DIR="$target" cargo build --locked --profile test --bin rpgc
# Outside the source tree, so the tests import the installed package, not python/rpgc.
(cd "$(mktemp -d)" && RPGC_BIN="$target/debug/rpgc" python -m pytest -q -p no:cacheprovider "$OLDPWD/python/tests")
RPGC_DEMO_BUDGET=tiny python .ci/run_notebook.py examples/notebooks/demo.ipynb
