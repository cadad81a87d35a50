#!/usr/bin/env bash
# The digests of a whole demo tree, to show that a change leaves every output byte-identical.
#
#   scripts/demo-digests.sh record [FILE]   run the medium demo and write its digests to FILE
#   scripts/demo-digests.sh check  [FILE]   run it again and compare (exit 1 on any difference)
#
# FILE defaults to scripts/demo-digests/medium.sha256. The demo is `wamdata demo --scale medium
# --max-steps 20 --eval 8` (every stage; training cut to 20 steps to keep it to minutes), run with
# the debug binary `cargo build -p wamdata-cli` makes (WAMDATA_BIN overrides it), into
# /tmp/wamdata-demo-digests/demo (WAMDATA_DIGEST_DIR overrides it; kept for a look afterwards). The file lists
# `sha256  path` for every file of the tree, sorted by path. A refactor must leave it unchanged; an
# intended difference is recorded again, and the commit says which files moved and why.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mode="${1:-}"
file="${2:-$root/scripts/demo-digests/medium.sha256}"
bin="${WAMDATA_BIN:-$root/target/debug/wamdata}"
case "$mode" in record | check) ;; *)
  echo "usage: $0 record|check [FILE]" >&2
  exit 2
  ;;
esac
[ -x "$bin" ] || { echo "$bin: not built (cargo build -p wamdata-cli)" >&2; exit 2; }
# A fixed place: the outputs record their absolute paths (the sample's roots), so the tree's
# bytes depend on where it is written.
work="${WAMDATA_DIGEST_DIR:-/tmp/wamdata-demo-digests}"
rm -rf "$work"
mkdir -p "$work"
"$bin" demo --quiet --scale medium --max-steps 20 --eval 8 --out "$work/demo" >/dev/null
# The trainer's metrics.jsonl records its wall-clock throughput (samples_per_s,
# data_wait_frac) beside the deterministic values: those two keys are left out of its digest.
digests() {
  (cd "$1" && find . -type f -print0 | LC_ALL=C sort -z | while IFS= read -r -d '' f; do
    case "$f" in
    */metrics.jsonl)
      d=$(python3 -c 'import json,sys
for line in open(sys.argv[1]):
    r = json.loads(line); r.pop("samples_per_s", None); r.pop("data_wait_frac", None)
    print(json.dumps(r, sort_keys=True))' "$f" | sha256sum | cut -d" " -f1)
      echo "$d  $f (timing left out)"
      ;;
    *) sha256sum "$f" ;;
    esac
  done)
}
if [ "$mode" = record ]; then
  mkdir -p "$(dirname "$file")"
  digests "$work/demo" >"$file"
  echo "recorded $(wc -l <"$file") digests in $file"
else
  if diff <(digests "$work/demo") "$file" >"$work/diff"; then
    echo "all $(wc -l <"$file") files byte-identical to $file"
  else
    echo "outputs differ from $file (< now, > recorded):" >&2
    cat "$work/diff" >&2
    exit 1
  fi
fi
