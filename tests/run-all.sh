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

step "build every target with clippy (warnings are errors)"
cargo test --workspace --release --all-targets --no-run

step "cargo test (release)"
cargo test --workspace --release

# ---- fuzz smoke (issue 12: robustness) -------------------------------------------------
# Every fuzz target of fuzz/ (cargo-fuzz, libFuzzer) for 30 s, from its committed corpus and
# the inputs of crashes found and fixed (fuzz/regressions). The fuzz crate is a workspace of
# its own, built in a target directory of its own (every dependency instrumented);
# RUSTC_BOOTSTRAP=1 lets the stable toolchain use libFuzzer's -Z flags. New corpus entries go
# to a temporary directory, never into the repository. tests/ROBUSTNESS.md has the long runs.
step "fuzz smoke: 30 s per target"
if ! cargo fuzz --version >/dev/null 2>&1; then
  cargo install --locked --quiet cargo-fuzz
fi
fuzz_target_dir="${CARGO_TARGET_DIR:-$PWD/target}/fuzz"
fuzz_tmp="$(mktemp -d)"
for target in grpc_requests rig_payloads params_json npy_input protocol_json; do
  mkdir -p "$fuzz_tmp/$target" "fuzz/corpus/$target" "fuzz/regressions/$target"
  if ! (cd fuzz && env -u RUSTC_WORKSPACE_WRAPPER -u CLIPPY_ARGS RUSTC_BOOTSTRAP=1 CARGO_TARGET_DIR="$fuzz_target_dir" \
    cargo fuzz run --sanitizer none "$target" "$fuzz_tmp/$target" "corpus/$target" "regressions/$target" -- \
    -max_total_time=30 -timeout=10 -rss_limit_mb=2048 -artifact_prefix="$fuzz_tmp/$target-" -print_final_stats=1 \
    >"$fuzz_tmp/$target.log" 2>&1); then
    tail -n 40 "$fuzz_tmp/$target.log" >&2
    echo "fuzz target $target failed; its inputs are in $fuzz_tmp" >&2
    exit 1
  fi
  grep -E "^stat::(number_of_executed_units|peak_rss_mb|new_units_added)" "$fuzz_tmp/$target.log" | sed "s/^/  $target /"
done
rm -rf "$fuzz_tmp"
# ---- end of fuzz smoke -------------------------------------------------------------------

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
