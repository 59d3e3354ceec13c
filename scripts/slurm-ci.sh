#!/usr/bin/env bash
# The README's Slurm workflow against a real one-node Slurm (scripts/local-slurm.sh):
# an `sbatch --array` of shards (scripts/shards.sbatch, as the README gives it), one task
# preempted midway (scancel, then requeued) that resumes from its journal, then
# `histnav eval merge`, which must be byte-identical to the unsharded run. Run by
# .ci/run; needs root. HISTNAV (default target/debug/histnav) is the binary under test.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
bin=$(realpath "${HISTNAV:-target/debug/histnav}")
eval "$(scripts/local-slurm.sh start)"
trap '"$root/scripts/local-slurm.sh" stop' EXIT
work=$(mktemp -d)
mkdir -p "$work/bin"
ln -s "$bin" "$work/bin/histnav"
export PATH=$work/bin:$PATH
# The array's tasks run in $work: the binary by its absolute path (shards.sbatch reads
# HISTNAV, and a relative one given to this script would not resolve there).
export HISTNAV=$bin
cd "$work"

# Small enough for CI, large enough that a task is caught midway: 3 shards of 13 episodes
# (uneven: 5, 4, 4) under two policies, one episode at a time per task.
export EPISODES=builtin:13@1 POLICY=full,fbe HISTNAV_ARGS="--resolution 160x120 --threads 1"
# shellcheck disable=SC2086
histnav run --episodes "$EPISODES" --policy "$POLICY" --out unsharded.json $HISTNAV_ARGS >/dev/null 2>&1

# One array job with task 0 preempted midway; returns 3 when the task finished before
# the preemption reached it (the race is lost, nothing was tested: try again).
array_with_preemption() {
    rm -f r.*.json r.*.journal slurm-*.out
    job=$(sbatch --parsable --array=0-2 "$root/scripts/shards.sbatch")
    echo "slurm: submitted array job $job (3 tasks)"
    # Preempt task 0 once its journal of the first policy holds a finished episode (the
    # opening line + 1).
    local j=r.0.full.json.journal
    for _ in $(seq 2400); do
        [ -f $j ] && [ "$(wc -l <$j)" -ge 2 ] && break
        sleep 0.05
    done
    [ -f $j ] && [ "$(wc -l <$j)" -ge 2 ] || { echo "slurm: task 0 finished no episode in 120 s"; cat slurm-*.out; exit 1; }
    scancel "${job}_0"
    for _ in $(seq 600); do
        [ -z "$(squeue -h -j "${job}_0" -o %T 2>/dev/null)" ] && break
        sleep 0.1
    done
    if [ -f r.0.full.json ] || [ ! -f $j ]; then
        scancel "$job" || true
        return 3
    fi
    echo "slurm: task 0 cancelled with $(($(wc -l <$j) - 1)) of 5 episodes of the first policy journaled; requeued"
    scontrol requeue "${job}_0"
    # Slurm holds a requeued job back for a while before it is eligible again; start it now.
    scontrol update JobId="${job}_0" StartTime=now
    # Wait for every task (the requeued one included) to end.
    for _ in $(seq 1800); do
        [ -z "$(squeue -h -j "$job" 2>/dev/null)" ] && break
        sleep 0.5
    done
    [ -z "$(squeue -h -j "$job" 2>/dev/null)" ] || { echo "slurm: the array did not finish in 15 min"; squeue; exit 1; }
}
for attempt in 1 2 3; do
    rc=0
    array_with_preemption || rc=$?
    [ $rc = 0 ] && break
    [ $rc = 3 ] || exit $rc
    echo "slurm: task 0 finished before its preemption arrived (attempt $attempt); again"
    [ "$attempt" != 3 ] || { echo "slurm: the preemption never arrived in time"; exit 1; }
done
for i in 0 1 2; do
    for p in full fbe; do
        [ -f "r.$i.$p.json" ] || { echo "slurm: task $i wrote no $p results"; cat "slurm-${job}_$i.out"; exit 1; }
    done
done
grep -q "full: resuming, [1-9][0-9]* of 5 episodes finished already" "slurm-${job}_0.out" ||
    { echo "slurm: the requeued task did not resume from its journal"; cat "slurm-${job}_0.out"; exit 1; }
for p in full fbe; do
    histnav eval merge r.*.$p.json --out merged.$p.json 2>&1
    cmp merged.$p.json unsharded.$p.json
done
echo "slurm: 3 array tasks x 2 policies (one task preempted and resumed) merged byte-identical to the unsharded run"
cd "$root"
rm -rf "$work"
