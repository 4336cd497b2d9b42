#!/usr/bin/env bash
# Time-boxed libFuzzer runs of every fuzz target of fuzz/ (cargo-fuzz), or of the ones named:
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]      # default 300 s, every target
#
# Each target starts from its committed corpus (fuzz/corpus/TARGET) and the inputs of crashes
# found and fixed (fuzz/regressions/TARGET); the units it adds go into fuzz/corpus/TARGET,
# which is then minimized (`cargo fuzz cmin`) so that what is committed stays small. The test
# command (tests/run-all.sh) does not fuzz: it replays those same files through the same
# harness functions (crates/pamrc-fuzz) as an ordinary `cargo test`.
#
# The fuzz crate is a workspace of its own, built in a target directory of its own (every
# dependency instrumented); RUSTC_BOOTSTRAP=1 lets the stable toolchain use libFuzzer's -Z
# flags; `--sanitizer none` (no AddressSanitizer: the code under test is safe Rust, and ASan
# would slow each execution several times). A crash stops the script with the input under
# fuzz/artifacts/TARGET/; once fixed, that input belongs in fuzz/regressions/TARGET/.
# Per target, it prints libFuzzer's figures: executions, new units, peak RSS, the corpus size.
# tests/ROBUSTNESS.md records the runs.
set -euo pipefail
cd "$(dirname "$0")/.."

all_targets=(grpc_requests rig_payloads params_json npy_input protocol_json)
seconds="${1:-300}"
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
  echo "usage: scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...] (targets: ${all_targets[*]})" >&2
  exit 2
fi
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all_targets[@]}")
for t in "${targets[@]}"; do
  if [[ ! " ${all_targets[*]} " =~ " $t " ]]; then
    echo "unknown fuzz target $t (targets: ${all_targets[*]})" >&2
    exit 2
  fi
done

if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "==> installing cargo-fuzz" >&2
  cargo install --locked cargo-fuzz
fi

# Not the main workspace's clippy wrapper, and a target directory apart from its builds.
unset RUSTC_WORKSPACE_WRAPPER CLIPPY_ARGS
export RUSTC_BOOTSTRAP=1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}/fuzz"
logs="$(mktemp -d)"
echo "==> building the fuzz targets (instrumented) in $CARGO_TARGET_DIR" >&2
(cd fuzz && cargo fuzz build --sanitizer none)

printf '\n| target | seconds | executions | exec/s | new units | corpus before -> after (minimized) | peak RSS MB | crashes |\n|---|---|---|---|---|---|---|---|\n' >"$logs/summary.md"
status=0
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t" "fuzz/regressions/$t" "fuzz/artifacts/$t"
  before=$(find "fuzz/corpus/$t" -type f | wc -l)
  echo "==> fuzzing $t for $seconds s (corpus: $before files; log $logs/$t.log)" >&2
  set +e
  (cd fuzz && cargo fuzz run --sanitizer none "$t" "corpus/$t" "regressions/$t" -- \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -artifact_prefix="artifacts/$t/" -print_final_stats=1) >"$logs/$t.log" 2>&1
  rc=$?
  set -e
  stat() { grep -E "^stat::$1:" "$logs/$t.log" | tail -n1 | awk '{print $2}'; }
  execs=$(stat number_of_executed_units)
  new=$(stat new_units_added)
  rss=$(stat peak_rss_mb)
  took=$(stat average_exec_per_sec)
  crashes=$(find "fuzz/artifacts/$t" -type f | wc -l)
  if [ "$rc" -ne 0 ] || [ "$crashes" -gt 0 ]; then
    tail -n 40 "$logs/$t.log" >&2
    echo "fuzz target $t failed (exit $rc); its crashing inputs are in fuzz/artifacts/$t/" >&2
    status=1
    after="$(find "fuzz/corpus/$t" -type f | wc -l) (not minimized)"
  else
    # Minimize what the run added, so the committed corpus keeps only inputs that matter.
    (cd fuzz && cargo fuzz cmin --sanitizer none "$t" "corpus/$t" -- -rss_limit_mb=2048) >"$logs/$t.cmin.log" 2>&1
    after=$(find "fuzz/corpus/$t" -type f | wc -l)
    rmdir "fuzz/artifacts/$t" 2>/dev/null || true
  fi
  printf '| `%s` | %s | %s | %s | %s | %s -> %s | %s | %s |\n' "$t" "$seconds" "${execs:-?}" "${took:-?}" "${new:-?}" "$before" "$after" "${rss:-?}" "$crashes" | tee -a "$logs/summary.md" >&2
done
rmdir fuzz/artifacts 2>/dev/null || true
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg) ($(nproc) cores)" >>"$logs/summary.md"
cat "$logs/summary.md"
echo "logs: $logs" >&2
exit "$status"
