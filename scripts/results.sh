#!/usr/bin/env bash
# Regenerates the runs behind docs/results.md: builtin:300@2024 at 160x120 (the builtin
# simulated world, simulated oracles), every policy and ablation, each into OUT/<name>.json,
# then prints the comparison table (95 % bootstrap intervals) and the failure causes.
#   scripts/results.sh [OUT]    (default: target/results; about 10 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/results}"
mkdir -p "$out"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/histnav"
set_="builtin:300@2024"
common=(--episodes "$set_" --resolution 160x120 --threads "${THREADS:-2}")
run() { local name="$1"; shift; echo "== $name: $*" >&2; "$bin" run "${common[@]}" "$@" --out "$out/$name.json" > /dev/null; }
run fbe --policy fbe
run vlfm --policy vlfm
# The ablation matrix: history in the prompt (H) × the paper's fallback (F) × the
# flip-flop commitment (C, ours). full = H1 F1 C0, no-history = H0 F0 C0.
for h in on off; do for f in on off; do for c in on off; do
  run "abl-h${h}-f${f}-c${c}" --policy full --prompt-history "$h" --paper-fallback "$f" --flip-flop "$c"
done; done; done
# The simulated VLM's semantic skill (full; skill 1 is abl-hon-fon-coff).
for s in 0 0.25 0.5 0.75; do run "skill-$s" --policy full --vlm-skill "$s"; done
for s in 0 0.5; do run "vlfm-skill-$s" --policy vlfm --vlm-skill "$s"; done
# What the verifier is shown.
for v in crop both; do run "verify-$v" --policy full --verify-image "$v"; done
"$bin" eval table "$out"/*.json | grep -E '^\| (run|---)|\| all \|'
echo
python3 scripts/causes.py "$out"/*.json
"$bin" eval plot "$out"/{fbe,vlfm,skill-0,skill-0.25,skill-0.5,skill-0.75,abl-hon-fon-coff}.json --out "$out/plots"
