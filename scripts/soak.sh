#!/usr/bin/env bash
# Soak: 1000 short episodes (160x120, --max-steps 60) recorded and replayed; peak
# resident memory after 100 and after 1000 episodes should be flat (bounded per episode,
# not per run). Not a CI test: a figure for docs/performance.md.
#   scripts/soak.sh [N=1000]
set -euo pipefail
cd "$(dirname "$0")/.."
n="${1:-1000}"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/histnav"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
peak() { /usr/bin/time -f "%M %e" "$@" 2>&1 >/dev/null | tail -1; }
for count in 100 "$n"; do
  rec="$work/rec-$count"
  read -r kb s < <(peak "$bin" run --episodes "builtin:$count@2024" --policy full --resolution 160x120 \
    --max-steps 60 --threads 2 --record "$rec" --out "$work/r-$count.json")
  echo "record $count episodes: peak RSS $((kb / 1024)) MB, $s s"
  read -r kb s < <(peak "$bin" replay "$rec" --threads 2)
  echo "replay $count traces:   peak RSS $((kb / 1024)) MB, $s s"
done
