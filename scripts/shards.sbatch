#!/usr/bin/env bash
# One shard of an episode set per Slurm array task: `sbatch scripts/shards.sbatch` runs
# shard I of N in task I (N = the array's size, 8 unless --array says otherwise), each
# into r.I.json (r.I.POLICY.json for several policies); `histnav eval merge r.*.json`
# then joins them, byte-identical to an unsharded run. A requeued (preempted) task
# resumes from its journal (r.I.json.journal) instead of starting over. Set EPISODES,
# POLICY (comma separated) or HISTNAV_ARGS (more `histnav run` options) to change the run,
# HISTNAV to the binary's path (default: `histnav` on PATH, as `cargo install --locked
# --path .` puts it there).
#SBATCH --job-name=histnav
#SBATCH --array=0-7
#SBATCH --requeue
#SBATCH --output=slurm-%A_%a.out
#SBATCH --open-mode=append
set -euo pipefail
out=r.$SLURM_ARRAY_TASK_ID.json
resume=
for j in "$out.journal" "r.$SLURM_ARRAY_TASK_ID".*.json.journal; do
    if [ -f "$j" ]; then resume=--resume; fi
done
bin="${HISTNAV:-histnav}"
if ! command -v "$bin" >/dev/null; then
    echo "shards.sbatch: no histnav binary at '$bin': install it (cargo install --locked --path .) or set HISTNAV=/path/to/histnav" >&2
    exit 2
fi
# shellcheck disable=SC2086 # HISTNAV_ARGS is a list of options
"$bin" run --episodes "${EPISODES:-builtin:1000@1}" --policy "${POLICY:-full}" \
    --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --out "$out" $resume ${HISTNAV_ARGS:-}
