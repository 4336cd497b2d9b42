#!/usr/bin/env bash
# Runs every check of the project: formatting, lints, the Rust test suite (unit, property,
# integration and the experiments' acceptance checks, in release mode) and the Python suite.
# This is the README's test command; .ci/run calls it on a fresh clone.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pamrc-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

step() { printf '\n==> %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --release -- -D warnings

# The Python package goes in before `cargo test`: tests/rig_zenoh drives its rig-agent
# template as a real process.
if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
  step "install the python package (with test extras)"
  python3 -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
  python3 -m pip install --quiet -e "clients/python[test]"
fi

step "cargo test (release)"
cargo test --workspace --release

if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
  step "python client"
  # pytest exit code 5 ("no tests collected") must fail the run.
  (cd clients/python && python3 -m pytest -q)
fi

step "all checks passed"
