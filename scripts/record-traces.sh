#!/usr/bin/env bash
# Re-records the shipped traces in traces/ (builtin simulated world, simulated oracles,
# 160x120). Run after a deliberate behaviour change, then review the snapshot diffs:
#   scripts/record-traces.sh && cargo insta test && cargo insta review
# The episodes were selected from builtin:40@2024 to cover a success with an oscillation
# fallback, a rejected verification, failures (a wrong stop, a failure with fallbacks), the
# no-history ablation and the FBE baseline.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked
rm -f traces/*.mcap
for policy in full no-history fbe; do
  ./target/release/histnav run --episodes "traces/episodes.$policy.json" --policy "$policy" \
    --resolution 160x120 --record traces --threads 2 > /dev/null
done
ls -l traces/*.mcap
