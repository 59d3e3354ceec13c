#!/usr/bin/env bash
# Re-records the shipped traces in traces/ (builtin simulated world, simulated oracles,
# 160x120) after a deliberate behaviour change. The workflow (README, "The research
# workflow"): change → cargo test → histnav replay traces → this script → review the
# snapshot diffs (cargo insta review, or cargo insta pending-snapshots then accept).
#
# Safe: it builds first, records into a temporary directory, and replaces traces/*.mcap
# only when every episode recorded; a trace whose recorded content did not change (the
# git revision aside: `histnav inspect` reports its content_sha256) keeps its bytes.
# The episode lists are traces/episodes.<set>.json, selected from builtin:40@2024 so the
# set covers what tests/suite/golden.rs asserts: the paper's action-history fallback (0005), a
# rejected verification (0019), unparseable replies, wrong stops (0023; 0019 for fbe and
# vlfm), the no-history ablation, FBE, VLFM's policy (0019, 0001) and, recorded with
# --flip-flop on, the flip-flop commitment (0021). One episode (0019) under every policy.
set -euo pipefail
cd "$(dirname "$0")/.."
# The revision the traces were recorded on (the commit this change builds on).
HISTNAV_GIT_REVISION="$(git rev-parse --short=12 HEAD 2>/dev/null || echo unknown)"
export HISTNAV_GIT_REVISION
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/histnav"
[ -x "$bin" ] || { echo "record-traces: no binary at $bin" >&2; exit 1; }
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir "$work/new" "$work/old"
# <set>: the policy, then the switches that set records with.
while read -r set policy switches; do
  # shellcheck disable=SC2086 # the switches are words
  "$bin" run --episodes "traces/episodes.$set.json" --policy "$policy" $switches \
    --resolution 160x120 --record "$work/new" --threads 2 > /dev/null
done <<'SETS'
full full
no-history no-history
fbe fbe
vlfm vlfm
full+flip-flop full --flip-flop on
SETS
content() { "$bin" inspect --json "$1" | sed -n 's/.*"content_sha256": "\([0-9a-f]*\)".*/\1/p'; }
changed=0
for f in "$work"/new/*.mcap; do
  name="$(basename "$f")"
  if [ -f "traces/$name" ] && [ -n "$(content "$f")" ] && [ "$(content "traces/$name")" = "$(content "$f")" ]; then
    cp -p "traces/$name" "$f"
  else
    echo "re-recorded: traces/$name"
    changed=$((changed + 1))
  fi
done
# Every episode recorded: swap the sets (the old one is kept until the new one is in).
mv traces/*.mcap "$work/old/" 2>/dev/null || true
if ! cp "$work"/new/*.mcap traces/; then
  cp "$work"/old/*.mcap traces/
  echo "record-traces: could not write traces/, the old traces are back" >&2
  exit 1
fi
echo "$changed of $(ls "$work"/new/*.mcap | wc -l) traces changed"
