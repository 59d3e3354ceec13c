#!/usr/bin/env bash
# Regenerates the runs behind docs/results.md: builtin:300@2024 at 160x120 (the builtin
# simulated world, simulated oracles), every policy and ablation, the perception
# correlation and out-of-place sweeps, and the held-out builtin:300@7351, each into
# OUT/<name>.json; then prints the comparison table (95 % intervals) and the failure causes.
#   scripts/results.sh [OUT]    (default: target/results; about 25 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/results}"
mkdir -p "$out"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/histnav"
# The main set, and a second one of 300 that nothing was tuned on (its seed was drawn
# after every mechanism and default here was fixed, and is used for nothing else).
set_="builtin:300@2024"
held_out="builtin:300@7351"
common=(--resolution 160x120 --threads "${THREADS:-2}")
run() { local name="$1" episodes="$2"; shift 2; echo "== $name: $episodes $*" >&2; "$bin" run --episodes "$episodes" "${common[@]}" "$@" --out "$out/$name.json" > /dev/null; }
run fbe "$set_" --policy fbe
run vlfm "$set_" --policy vlfm
# The ablation matrix: history in the prompt (H) × the paper's fallback (F) × the
# flip-flop commitment (C, ours). full = H1 F1 C0, no-history = H0 F0 C0.
for h in on off; do for f in on off; do for c in on off; do
  run "abl-h${h}-f${f}-c${c}" "$set_" --policy full --prompt-history "$h" --paper-fallback "$f" --flip-flop "$c"
done; done; done
# The simulated VLM's semantic skill (full; skill 1 is abl-hon-fon-coff).
for s in 0 0.25 0.5 0.75; do run "skill-$s" "$set_" --policy full --vlm-skill "$s"; done
for s in 0 0.5; do run "vlfm-skill-$s" "$set_" --policy vlfm --vlm-skill "$s"; done
# What the verifier is shown.
for v in crop both; do run "verify-$v" "$set_" --policy full --verify-image "$v"; done
# How far the simulated detector's and verifier's mistakes fall on the same instances
# (0.5, the default, is the runs above).
for c in 0 0.25 0.75 1; do
  run "corr-$c" "$set_" --policy full --perception-correlation "$c"
  run "fbe-corr-$c" "$set_" --policy fbe --perception-correlation "$c"
done
# The share of target objects moved out of the rooms the simulated VLM's priors expect
# (0.15, the default, is the runs above).
for m in 0 0.3 0.5; do for p in full fbe vlfm; do
  run "misplaced-$m-$p" "$set_,misplaced=$m" --policy "$p"
done; done
# The held-out set: the three comparisons the doc makes.
for p in full no-history fbe vlfm; do run "heldout-$p" "$held_out" --policy "$p"; done
"$bin" eval table "$out"/*.json | grep -E '^\| (run|---)|\| all \|'
echo
python3 scripts/causes.py "$out"/*.json
"$bin" eval plot "$out"/{fbe,vlfm,skill-0,skill-0.25,skill-0.5,skill-0.75,abl-hon-fon-coff}.json --out "$out/plots"
