#!/usr/bin/env bash
# The environment protocol's overhead against in-process (docs/performance.md,
# "Environment protocol"): N pairs per resolution, each an in-process run and the same
# episodes through `histnav sim-server` behind `--sim exec:`, back to back; prints each
# pair's overhead and the median. Single runs on a shared VM move by ±10 %: read medians.
#   scripts/protocol-bench.sh [PAIRS] [RESOLUTION…]     (default: 8 pairs, 640x480 160x120)
# Extra `histnav run` options for the exec runs go in EXEC_ARGS (e.g. --env-frames pipe).
set -euo pipefail
cd "$(dirname "$0")/.."
pairs=${1:-8}
shift || true
resolutions=("${@:-640x480}")
[ $# -gt 0 ] || resolutions=(640x480 160x120)
cargo build --release --quiet
bin=$PWD/target/release/histnav
set=builtin:6@2024
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
wall() { /usr/bin/time -f %e -o "$out/t" "$@" >/dev/null 2>&1; cat "$out/t"; }
for r in "${resolutions[@]}"; do
    ratios=()
    for i in $(seq "$pairs"); do
        a=$(wall "$bin" run --episodes $set --policy full --resolution "$r" --threads 1 --out "$out/a.json")
        # shellcheck disable=SC2086
        b=$(wall "$bin" run --sim "exec:$bin sim-server --episodes $set --resolution $r" ${EXEC_ARGS:-} \
            --episodes $set --policy full --resolution "$r" --threads 1 --out "$out/b.json")
        ratios+=("$(python3 -c "print(f'{$b / $a - 1:+.1%}')")")
        echo "$r pair $i: in-process $a s, over the protocol $b s (${ratios[-1]})"
    done
    python3 -c "import statistics,sys; v=sorted(float(x.rstrip('%'))/100 for x in sys.argv[1:]); print(f'$r: median overhead {statistics.median(v):+.1%} over {len(v)} pairs')" "${ratios[@]}"
done
