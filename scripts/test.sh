#!/usr/bin/env bash
# The test command (README quick start, second command; `.ci/run` runs exactly this):
# system packages and the Python test environment (idempotent), then format check, clippy with
# warnings as errors, and the whole test suite with cargo-nextest in the dev profile.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

bash scripts/setup.sh --deps-only

echo "[test] cargo fmt --check" >&2
cargo fmt --all -- --check

echo "[test] cargo clippy -D warnings" >&2
cargo clippy --workspace --all-targets --locked -- -D warnings

echo "[test] cargo build (every target, dev profile)" >&2
# One build of every target, so the e2e tests find the wamdata binary built with the same
# features as the test binaries (nothing is compiled twice).
cargo build --workspace --all-targets --locked

echo "[test] cargo nextest run" >&2
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --locked --no-fail-fast
else
  echo "[test] cargo-nextest not found; falling back to cargo test" >&2
  cargo test --workspace --locked --no-fail-fast
fi
