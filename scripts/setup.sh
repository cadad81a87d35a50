#!/usr/bin/env bash
# Set up everything wamdata needs on a fresh Debian 12 machine, idempotently:
#   1. the system packages the crates build against (FFmpeg, HDF5, SQLite, zstd, clang for bindgen,
#      the ffmpeg CLI),
#   2. a project-local Python virtual environment (.venv) with the third-party writers and readers
#      the tests use (pyarrow, polars, h5py, rosbags, mcap, tfrecord, ...),
#   3. the release binary (target/release/wamdata).
#
# Usage: scripts/setup.sh [--deps-only]
#   --deps-only   steps 1 and 2 only (what the test command needs); no release build.
# Running it again is cheap: installed packages and an up-to-date venv are detected and skipped.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

deps_only=0
for arg in "$@"; do
  case "$arg" in
    --deps-only) deps_only=1 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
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

[ "$deps_only" -eq 1 ] && exit 0

# 3. The release binary -------------------------------------------------------------------------
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup.sh: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi
say "building the release binary (a clean build takes ~15 min on 2 cores)"
cargo build --release --locked -p wamdata-cli
say "done: target/release/wamdata"
