#!/usr/bin/env bash
# CI suite: a short, time-bounded fuzzing pass over the CDR decoder, the MCAP reader and the
# parameter / YAML parser (issue 31; what runs locally and for how long: fuzz/README.md).
#
# 1. Always: the property-based fuzz tests (proptest, tests/fuzz_*.rs of rz_msgs, rz_bags and
#    rz_node) with RZ_FUZZ_CASES cases per property (default 20000, ten times `cargo test`'s),
#    which also replay the committed corpus fuzz/corpus/<target>/.
# 2. When cargo-fuzz is installed (`cargo install cargo-fuzz`; RZ_FUZZ_INSTALL=1 installs it
#    from crates.io): each coverage-guided target for RZ_FUZZ_SECONDS seconds (default 10; 0
#    skips) over the committed corpus, libFuzzer on stable Rust via RUSTC_BOOTSTRAP=1 (the
#    sanitizer flags are nightly-only). New inputs go to a scratch folder, not the repo. Any
#    crash, out-of-memory or timeout fails the suite and leaves its input in fuzz/artifacts/.
# CARGO_TARGET_DIR is respected (scripts/test-all exports it).
set -euo pipefail
cd "$(dirname "$0")/../.."

RZ_CACHE="${RZ_CACHE:-$HOME/.cache/robustzero}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$RZ_CACHE/target}"
CASES="${RZ_FUZZ_CASES:-20000}"
SECONDS_PER_TARGET="${RZ_FUZZ_SECONDS:-10}"

fail() { echo "17-fuzz: FAIL: $*" >&2; exit 1; }

echo "17-fuzz: proptest targets, $CASES cases per property"
# --workspace keeps the features `cargo test --workspace` built with: no rebuild.
RZ_FUZZ_CASES="$CASES" timeout 900 cargo test --workspace --test 'fuzz_*' \
  || fail "property-based fuzz tests"

if [ "$SECONDS_PER_TARGET" = 0 ]; then
  echo "17-fuzz: RZ_FUZZ_SECONDS=0: libFuzzer pass skipped"
  echo "17-fuzz: passed"
  exit 0
fi
if ! cargo fuzz --version >/dev/null 2>&1 && [ "${RZ_FUZZ_INSTALL:-0}" = 1 ]; then
  timeout 600 cargo install cargo-fuzz --locked || fail "cargo install cargo-fuzz"
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "17-fuzz: cargo-fuzz not installed: libFuzzer pass skipped (RZ_FUZZ_INSTALL=1 installs it)"
  echo "17-fuzz: passed"
  exit 0
fi

export RUSTC_BOOTSTRAP=1
echo "17-fuzz: building the libFuzzer targets ($(cargo fuzz --version))"
timeout 1200 cargo fuzz build -O || fail "cargo fuzz build"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
# Per target: the malloc limit (MB) that counts as an absurd allocation.
for spec in cdr_decode:64:4096 mcap_read:256:16384 params:256:4096; do
  IFS=: read -r target malloc max_len <<<"$spec"
  mkdir -p "$scratch/$target"
  echo "17-fuzz: $target for ${SECONDS_PER_TARGET}s over fuzz/corpus/$target ($(ls fuzz/corpus/$target | wc -l) files)"
  timeout $((SECONDS_PER_TARGET + 120)) cargo fuzz run -O "$target" "$scratch/$target" "fuzz/corpus/$target" -- \
    -max_total_time="$SECONDS_PER_TARGET" -malloc_limit_mb="$malloc" -rss_limit_mb=2048 \
    -max_len="$max_len" -timeout=10 -print_final_stats=1 >"$scratch/$target.log" 2>&1 \
    || { tail -60 "$scratch/$target.log"; fail "libFuzzer target $target"; }
  grep -E '^stat::number_of_executed_units|^Done' "$scratch/$target.log" | sed "s/^/17-fuzz: $target: /"
done
echo "17-fuzz: passed"
