#!/usr/bin/env bash
# Runs every check of the project: formatting, lints, the Rust test suite (unit, property,
# integration, the namespace lab, the experiments' acceptance checks and the fuzz targets'
# committed inputs, in release mode, under cargo-nextest), the Python suite and the
# dashboard in a headless browser. No test asserts a timing or a rate (benches/ has those).
# This is the README's test command; .ci/run calls it on a fresh clone.
set -euo pipefail
cd "$(dirname "$0")/.."
# The target directory is cargo's own choice (./target unless CARGO_TARGET_DIR says
# otherwise), the same one `cargo run --release -- demo` used, so the tests reuse its build.
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

started=$SECONDS
step() { printf '\n==> [%dm%02ds] %s\n' $(((SECONDS - started) / 60)) $(((SECONDS - started) % 60)) "$*"; }

# tests/lab builds its hosts as network namespaces with `ip` and shapes links with `tc`
# (both iproute2). As root (CI) they are installed when missing; elsewhere the lab tests skip
# with a message saying so.
if [ "$(id -u)" = 0 ] && ! { command -v ip && command -v tc; } >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    step "install iproute2 (ip, tc) for the lab tests"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2 >/dev/null
  else
    echo "ip or tc missing and no apt-get: the lab tests will skip (install iproute2)" >&2
  fi
fi

step "cargo fmt --check"
cargo fmt --all -- --check

# The Rust tests run under cargo-nextest (below; this machine image has it). Elsewhere it is
# built from crates.io once, into the target directory's tools/ (kept with the build cache),
# not with the clippy wrapper of the workspace build that follows (its crates are not ours).
tools="${CARGO_TARGET_DIR:-$PWD/target}/tools"
export PATH="$PATH:$tools/bin"
if ! cargo nextest --version >/dev/null 2>&1; then
  step "install cargo-nextest into $tools"
  cargo install --locked --root "$tools" --target-dir "$tools/build" cargo-nextest
fi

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
# template as a real process. It goes into a virtual environment, never into the system
# interpreter (which Debian and Ubuntu protect from pip, PEP 668): the one already active
# ($VIRTUAL_ENV), else $PAMRC_VENV, else .venv/ at the repository root, created on first
# use. Its bin/ comes first on PATH, so `python3` in the tests is the environment's.
if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
  venv="${VIRTUAL_ENV:-${PAMRC_VENV:-.venv}}"
  if [ ! -x "$venv/bin/python3" ]; then
    step "create the python virtual environment $venv"
    if ! python3 -m venv "$venv" 2>/dev/null; then
      # No ensurepip (Debian/Ubuntu without python3-venv): an environment without pip,
      # which the system's pip then fills (pip >= 22.3 installs into another interpreter).
      rm -rf "$venv"
      if python3 -m venv --without-pip "$venv" && python3 -m pip --python "$venv/bin/python3" install --quiet pip; then
        :
      else
        echo "cannot create a Python virtual environment in $venv: install the venv module (Debian/Ubuntu: apt install python3-venv) or activate an environment first" >&2
        exit 1
      fi
    fi
  fi
  VIRTUAL_ENV="$(cd "$venv" && pwd)"
  export VIRTUAL_ENV PATH="$VIRTUAL_ENV/bin:$PATH"
  step "install the python package (with test extras) into $VIRTUAL_ENV"
  python3 -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
  python3 -m pip install --quiet -e "clients/python[test]"
fi

# Two builds that together are every target, each unit compiled once: the targets cargo-nextest
# runs (libs, bins, tests, and the examples as the programs they are: exactly what the
# nextest step below would otherwise build), then the benches. (`--all-targets` would build
# the examples a second time, in test mode, and the nextest step would then relink them.)
step "build every target with clippy (warnings are errors)"
cargo test --workspace --release --no-run
cargo test --workspace --release --benches --no-run

# ---- the client-side suites, beside the Rust tests ----------------------------------------
# The Python suite and the dashboard's browser tests drive real server processes and mostly
# wait on them, as most of nextest's tests do: they run in the background while nextest runs
# (the build above made the `pamrc` binary they start), each writing its log to the target
# directory, printed here when they end. None asserts a timing, so sharing the cores makes
# the run shorter, never red.
logs="${CARGO_TARGET_DIR:-$PWD/target}/run-all"
mkdir -p "$logs"
clients() {
  local status=0
  if [ -d clients/python ] && [ -f clients/python/pyproject.toml ]; then
    echo "==> python client (clients/python: pytest)"
    # pytest exit code 5 ("no tests collected") must fail the run.
    (cd clients/python && python3 -m pytest -q) || status=1
  fi
  # ---- dashboard (issue 14): end-to-end in a real headless browser ------------------------
  # Debian's Chromium, driven by playwright-core from npm (pinned in
  # tests/web/package-lock.json; playwright's own browser download is not used), against a
  # real `pamrc serve --sim 2 --http` whose sessions the Python client drives
  # (tests/web/drive.py). Screenshots: tests/web/out/.
  if [ -f tests/web/package.json ]; then
    echo "==> dashboard in headless Chromium (tests/web)"
    (cd tests/web && npm ci --no-audit --no-fund --silent && node --test --test-concurrency=1) || status=1
  fi
  return $status
}
if [ -f tests/web/package.json ] && [ ! -x /usr/bin/chromium ]; then
  if [ "$(id -u)" = 0 ]; then
    step "install chromium for the dashboard tests"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "the dashboard tests need Debian's chromium: apt-get install chromium" >&2
    exit 1
  fi
fi
step "python client and dashboard, in the background (log: $logs/clients.log)"
# In a process group of its own (monitor mode while it starts), so that a run stopped early
# (Ctrl-C, a failed step) takes the background suites and their servers with it.
set -m
clients >"$logs/clients.log" 2>&1 &
clients_pid=$!
set +m
trap 'kill -- -$clients_pid 2>/dev/null || true' EXIT

# ---- the Rust tests: cargo-nextest, each test a process of its own, several at once -----
# tests/nextest.toml: how many at once, the longest first, a hang guard per test. The same
# environment as the build above (the clippy wrapper included), so nothing is rebuilt. The
# fuzz targets' committed corpora and regressions replay here too, as ordinary tests of
# crates/pamrc-fuzz (the time-boxed libFuzzer runs are scripts/fuzz.sh, not part of this).
rust=0
step "cargo nextest run (release; unit, property, integration, lab, fuzz replay)"
cargo nextest run --workspace --release --config-file tests/nextest.toml || rust=1
# nextest does not run doctests: cargo's harness does (the client's examples compile).
step "doctests"
cargo test --workspace --release --doc || rust=1

step "waiting for the python client and dashboard suites"
client=0
wait $clients_pid || client=1
trap - EXIT
cat "$logs/clients.log"
if [ $rust != 0 ] || [ $client != 0 ]; then
  step "FAILED:$([ $rust != 0 ] && echo ' the Rust tests (above the python log)')$([ $client != 0 ] && echo ' the python client or dashboard suite (its log above)')"
  exit 1
fi
step "all checks passed"
