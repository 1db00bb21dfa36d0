#!/usr/bin/env bash
# The test command: install what is missing (ci/setup.sh), then format, lint and every test.
# `.ci/run` calls exactly this; so does a developer on a fresh machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
bash ci/setup.sh
export VOBENCH_PYTHON="$root/.venv/bin/python"
# A 0700 runtime dir keeps Mesa's software Vulkan quiet on machines without a session.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR" 2>/dev/null || true
step() { echo; echo "== $* =="; }
# A clean clone builds once: incremental state would only cost disk (~4 GB) and time.
[ "${CI:-}" = "true" ] && export CARGO_INCREMENTAL=0
# Disk is the first thing to run out on a small machine (a full disk shows as ld's
# "Bus error"): say how much there is, before and after.
disk() { df -h --output=avail,target "${CARGO_TARGET_DIR:-$root/target}" 2>/dev/null | tail -1 \
  || df -h --output=avail,target "$root" | tail -1; }
echo "disk free: $(disk)"
trap 'echo "disk free at exit: $(disk)"' EXIT
step "cargo fmt --check"
cargo fmt --all -- --check
step "cargo clippy --all-targets -- -D warnings"
cargo clippy --workspace --all-targets -- -D warnings
step "cargo test --workspace"
cargo test --workspace
step "vobench check scenes/*.toml"
cargo run -q -- check scenes/*.toml
step "vobench suite scenes/ --seeds 3 (VO in the loop, stand-in) against ci/drift-baseline.json"
# Fails on a regression against the committed baseline, or on a scene failing its pass
# criteria that the baseline does not know as failing. Each scene flies at three seeds and is
# judged on their majority and medians: one seed alone can flip on a rounding change.
# Reports: out/ci-suite/report.md, junit.xml.
cargo run -q -- suite scenes --seeds 3 --out out/ci-suite
