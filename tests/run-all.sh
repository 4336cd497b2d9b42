#!/usr/bin/env bash
# Runs every check of the project: formatting, lints, the Rust test suite (unit, property,
# integration and the experiments' acceptance checks, in release mode) and the Python suite.
# This is the README's test command; .ci/run calls it on a fresh clone.
set -euo pipefail
cd "$(dirname "$0")/.."
# The target directory is cargo's own choice (./target unless CARGO_TARGET_DIR says
# otherwise), the same one `cargo run --release -- demo` used, so the tests reuse its build.
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

started=$SECONDS
step() { printf '\n==> [%dm%02ds] %s\n' $(((SECONDS - started) / 60)) $(((SECONDS - started) % 60)) "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

# Clippy runs as the compiler of the workspace's own crates while their tests build (what
# `cargo clippy` does under `cargo check`, here with code generation), so the dependencies are
# neither checked a second time nor rebuilt: they come from `cargo build --release`'s
# artifacts (tests/layering.rs keeps the features of the two builds aligned). Every target
# (libs, bins, tests, examples, benches) is linted with warnings as errors.
if clippy_driver=$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver); then
  export RUSTC_WORKSPACE_WRAPPER="$clippy_driver"
  export CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
else
  echo "clippy-driver not found: install it with 'rustup component add clippy'" >&2
  exit 1
fi

# The Python package goes in before `cargo test`: tests/rig_zenoh drives its rig-agent
# template as a real process.
if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
  step "install the python package (with test extras)"
  python3 -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
  python3 -m pip install --quiet -e "clients/python[test]"
fi

step "build every target with clippy (warnings are errors)"
cargo test --workspace --release --all-targets --no-run

step "cargo test (release)"
cargo test --workspace --release

if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
  step "python client"
  # pytest exit code 5 ("no tests collected") must fail the run.
  (cd clients/python && python3 -m pytest -q)
fi

# ---- dashboard (issue 14): end-to-end in a real headless browser --------------------------
# Debian's Chromium, driven by playwright-core from npm (pinned in tests/web/package-lock.json;
# playwright's own browser download is not used), against a real `pamrc serve --sim 2 --http`
# whose sessions the Python client drives (tests/web/drive.py). Screenshots: tests/web/out/.
if [ -f tests/web/package.json ]; then
  step "dashboard in headless Chromium (tests/web)"
  if [ ! -x /usr/bin/chromium ]; then
    if [ "$(id -u)" = 0 ]; then
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
      echo "the dashboard tests need Debian's chromium: apt-get install chromium" >&2
      exit 1
    fi
  fi
  (cd tests/web && npm ci --no-audit --no-fund --silent && node --test --test-concurrency=1)
fi
# ---- end of the dashboard block -------------------------------------------------------------

step "all checks passed"
