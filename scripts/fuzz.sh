#!/usr/bin/env bash
# The fuzz run (docs/bad-inputs.md): the proptest-driven fuzz targets of the parsers, in release,
# with many cases. cargo-fuzz needs a nightly toolchain and this project builds on stable, so the
# targets are ordinary integration tests that draw arbitrary and mutated inputs from proptest:
#
#   wamdata-media   tests/fuzz_tfrecord.rs      TFRecord framing and tf.train.Example
#   wamdata-ingest  tests/fuzz_lerobot_meta.rs  LeRobot info.json, episodes/tasks jsonl and
#                                               parquet, path templates, frame tables
#   wamdata-shards  tests/fuzz_index.rs         the shard-set index.json + index.parquet reader
#   wamdata-media   tests/bag_fuzz.rs           ROS1 bags, MCAP (and a sqlite3 bag), CDR and
#                                               ROS1 message payloads
#
# Usage: scripts/fuzz.sh [CASES]   (default 20000 per property; FUZZ_SHARD_CASES for the shard
# index, whose cases each copy and reopen a shard set: default CASES / 10; FUZZ_BAG_CASES for the
# bags, whose cases each write and read four bag files: default CASES / 10; FUZZ_PROFILE=dev runs
# the dev profile instead of release, with overflow checks on). The targets are built and run
# with --workspace (the features unified as in the workspace build, so no target rebuilds
# another's dependencies).
# Prints, per target, the properties run, the cases, the CPU-minutes (user + sys) and the crashes
# found (failing properties: proptest prints the minimal failing input above the table). Exits 1
# when a target failed.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

cases=${1:-20000}
profile=${FUZZ_PROFILE:-release}
if [ "$profile" = release ]; then pflag=(--release); else pflag=(); fi
shard_cases=${FUZZ_SHARD_CASES:-$((cases / 10))}
bag_cases=${FUZZ_BAG_CASES:-$((cases / 10))}
targets=(
  "wamdata-media fuzz_tfrecord $cases"
  "wamdata-ingest fuzz_lerobot_meta $cases"
  "wamdata-shards fuzz_index $shard_cases"
  "wamdata-media bag_fuzz $bag_cases"
)

echo "[fuzz] building the targets ($profile)" >&2
tflags=()
for t in "${targets[@]}"; do
  read -r _ test _ <<<"$t"
  tflags+=(--test "$test")
done
cargo test "${pflag[@]}" -q --locked --workspace "${tflags[@]}" --no-run >&2 || exit 1

rows=()
failed=0
total_cpu=0
for t in "${targets[@]}"; do
  read -r pkg test n <<<"$t"
  log=$(mktemp)
  echo "[fuzz] $pkg/$test with PROPTEST_CASES=$n" >&2
  # GNU time: user and system CPU seconds of the test process and its threads
  PROPTEST_CASES=$n /usr/bin/time -f "%U %S %e" -o "$log.time" \
    cargo test "${pflag[@]}" -q --locked --workspace --test "$test" -- --test-threads=2 >"$log" 2>&1
  rc=$?
  # the last line: GNU time writes "Command exited with non-zero status N" above it
  read -r user sys wall < <(tail -n 1 "$log.time")
  cpu=$(awk -v u="$user" -v s="$sys" 'BEGIN { printf "%.2f", (u + s) / 60 }')
  total_cpu=$(awk -v a="$total_cpu" -v b="$cpu" 'BEGIN { printf "%.2f", a + b }')
  passed=$(grep -Eo '[0-9]+ passed' "$log" | awk '{s += $1} END {print s + 0}')
  crashes=$(grep -Eo '[0-9]+ failed' "$log" | awk '{s += $1} END {print s + 0}')
  if [ "$rc" -ne 0 ]; then
    failed=1
    if [ "$crashes" -eq 0 ]; then crashes="build/run error"; fi
    cat "$log" >&2
  fi
  rows+=("$(printf '%-15s %-18s %7s %8s %9s %8s %s' "$pkg" "$test" "$((passed))" "$n" "$cpu" "$wall" "$crashes")")
  rm -f "$log" "$log.time"
done

printf '\nprofile %s\n%-15s %-18s %7s %8s %9s %8s %s\n' "$profile" crate target passed cases cpu_min wall_s crashes
for r in "${rows[@]}"; do echo "$r"; done
echo "total CPU-minutes: $total_cpu"
exit "$failed"
