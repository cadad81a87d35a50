#!/usr/bin/env bash
# Set up everything wamdata needs on a fresh Debian 12 machine, idempotently:
#   1. the system packages the crates build against (FFmpeg, HDF5, SQLite, zstd, clang for bindgen,
#      the ffmpeg CLI),
#   2. a project-local Python virtual environment (.venv) with the third-party writers and readers
#      the tests use (pyarrow, polars, h5py, rosbags, mcap, tfrecord, ...),
#   3. the `wamdata` Python package (python/, pyo3 + maturin) built into .venv,
#   4. the release binary (target/release/wamdata).
#
# Usage: scripts/setup.sh [--deps-only]
#   --deps-only   steps 1 to 3 only (what the test command needs); no release binary.
# Running it again is cheap: installed packages and an up-to-date venv are detected and skipped.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

deps_only=0
for arg in "$@"; do
  case "$arg" in
    --deps-only) deps_only=1 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "setup.sh: unknown argument '$arg' (try --help)" >&2; exit 2 ;;
  esac
done

say() { printf '[setup] %s\n' "$*" >&2; }

# 1. System packages ----------------------------------------------------------------------------
apt_packages=(
  pkg-config clang libclang-dev                                        # bindgen (ffmpeg-sys-next)
  libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libswresample-dev   # ffmpeg-next
  libhdf5-dev                                                          # hdf5-metno
  libsqlite3-dev                                                       # rusqlite (rosbag2 sqlite3 storage)
  libzstd-dev                                                          # zstd-sys through pkg-config (parquet's zstd)
  ffmpeg                                                               # CLI: ffprobe and test videos
)
missing=()
for p in "${apt_packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  say "installing system packages: ${missing[*]}"
  sudo_cmd=""
  if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  say "system packages present"
fi

# 2. Python virtual environment for the test-only third-party readers and writers -------------
req="$root/scripts/requirements-test.txt"
venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  say "creating the Python test environment in .venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  echo "$want" > "$stamp"
else
  say "Python test environment up to date"
fi

# 2b. The wamdata Python package (python/: pyo3 + maturin) into .venv ------------------------------
# Built in release mode into the shared target directory and installed editable; skipped when a
# stamp of every source it is built from (python/, the crates it wraps, Cargo.lock) is unchanged
# and the extension imports. The e2e tests (tests/tests/e2e/python_torch.rs) need it.
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup.sh: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi
py_stamp="$venv/.wamdata-python.sha256"
py_want=$( { find python/Cargo.toml python/pyproject.toml python/src python/wamdata \
    shards/Cargo.toml shards/src manifests/Cargo.toml manifests/src media/Cargo.toml media/src \
    train/Cargo.toml train/src -type f \( -name '*.rs' -o -name '*.py' -o -name '*.toml' \) \
    -print0 | sort -z | xargs -0 sha256sum; sha256sum Cargo.lock Cargo.toml; rustc -V; } \
  | sha256sum | cut -d' ' -f1)
if [ "$(cat "$py_stamp" 2>/dev/null)" = "$py_want" ] \
  && "$venv/bin/python" -c 'import wamdata._wamdata' >/dev/null 2>&1; then
  say "wamdata Python package up to date"
else
  say "building the wamdata Python package into .venv (maturin, release; ~9 min from clean on 2 cores)"
  log=$(mktemp)
  if ! VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" "$venv/bin/maturin" develop --release --locked \
      -m python/Cargo.toml >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "setup.sh: building the wamdata Python package failed (full log: $log)" >&2
    exit 1
  fi
  rm -f "$log"
  echo "$py_want" > "$py_stamp"
fi

[ "$deps_only" -eq 1 ] && exit 0

# 4. The release binary -------------------------------------------------------------------------
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup.sh: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi
say "building the release binary (a clean build takes ~15 min on 2 cores)"
cargo build --release --locked -p wamdata-cli
say "done: target/release/wamdata"
