#!/usr/bin/env bash
# Replays the shipped traces natively and under `qemu-x86_64 -cpu Nehalem` (a CPU without
# AVX: SIMD code paths picked at run time differ) and requires byte-identical --json.
# Needs Debian's qemu-user. Used by .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
case "$(uname -m)" in
  x86_64) ;;
  *) echo "replay-nehalem: not an x86-64 host; skipped"; exit 0 ;;
esac
command -v qemu-x86_64 >/dev/null || { echo "replay-nehalem: qemu-x86_64 missing (apt-get install qemu-user)"; exit 1; }
cargo build --release --locked
bin=target/release/histnav
out=$(mktemp -d)
"$bin" replay traces --json --threads 2 > "$out/native.json"
qemu-x86_64 -cpu Nehalem "$bin" replay traces --json --threads 2 > "$out/nehalem.json"
if cmp -s "$out/native.json" "$out/nehalem.json"; then
  echo "replay-nehalem: native and Nehalem (no AVX) replays are byte-identical ($(grep -c final_hash "$out/native.json") episodes)"
else
  diff "$out/native.json" "$out/nehalem.json" | head -40
  echo "replay-nehalem: MISMATCH between native and Nehalem replay"
  exit 1
fi
