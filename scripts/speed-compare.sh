#!/usr/bin/env bash
# Two builds of histnav side by side on this machine: whether they behave the same (the
# results JSON of fixed builtin runs, byte for byte) and how fast each one runs (steps per
# second on one core, in rounds that alternate old and new so that a busy minute of a
# shared machine slows both; and, where valgrind is installed, instructions per step,
# which another tenant's load does not move). What docs/performance.md's side-by-side
# figures are made with: the speed figures are printed, never judged.
#
#   scripts/speed-compare.sh OLD [NEW]
#
# OLD and NEW are git revisions, or paths to histnav binaries already built; NEW defaults
# to the working tree as it is. A revision is built --release in a worktree under
# target/speed-compare/ (one target directory for both, so the dependencies compile once);
# the working tree is built as `cargo build --release` builds it. Everything else the
# script writes is under target/speed-compare/ (SPEED_WORK names another directory).
#
# Settings (environment):
#   SPEED_EPISODES        the timed set (builtin:20@2024)
#   SPEED_POLICY          the timed policy (full)
#   SPEED_RESOLUTION      (160x120)
#   SPEED_ROUNDS          timed rounds per build (5)
#   SPEED_SAME_EPISODES   the set whose results must match (builtin:20@2024)
#   SPEED_SAME_POLICIES   the policies it is run with (full,no-history,fbe,vlfm)
#   SPEED_COUNT_EPISODES  the set counted under cachegrind (builtin:4@2024; none: skip)
# Exit status: 0 when the two builds behave the same; 1 when they do not (the figures are
# still printed) or a run fails (its log's tail is shown); 2 for bad input.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"

# The header from its usage line to its end, so the help cannot drift from the comment.
usage() { awk '!/^#/ && NR > 1 { exit } /^# +scripts\/speed-compare.sh OLD/ { on = 1 } on { sub(/^# ?/, ""); print }' "$0" >&2; exit 2; }
[ $# -ge 1 ] && [ $# -le 2 ] || usage
case "$1" in -h|--help) usage ;; esac

episodes="${SPEED_EPISODES:-builtin:20@2024}"
policy="${SPEED_POLICY:-full}"
resolution="${SPEED_RESOLUTION:-160x120}"
rounds="${SPEED_ROUNDS:-5}"
same_episodes="${SPEED_SAME_EPISODES:-builtin:20@2024}"
same_policies="${SPEED_SAME_POLICIES:-full,no-history,fbe,vlfm}"
count_episodes="${SPEED_COUNT_EPISODES:-builtin:4@2024}"
case "$rounds" in ''|*[!0-9]*|0) echo "speed-compare: SPEED_ROUNDS must be a positive whole number, not '$rounds'" >&2; exit 2 ;; esac

work="${SPEED_WORK:-$root/target/speed-compare}"
mkdir -p "$work/out"
worktrees=()
cleanup() {
  for w in "${worktrees[@]+"${worktrees[@]}"}"; do git worktree remove --force "$w" > /dev/null 2>&1 || true; done
}
trap cleanup EXIT

# Puts one side's binary at $work/histnav-SIDE: a path to an executable is copied as it
# is; a revision is checked out into a worktree and built there; "" is the working tree.
# (Called in this shell, not in a subshell, so the worktree is known to the cleanup.)
binary_of() {
  local side="$1" spec="$2" dest="$work/histnav-$1"
  if [ -z "$spec" ]; then
    echo "== $side: the working tree" >&2
    cargo build --release --locked --bin histnav >&2
    cp "${CARGO_TARGET_DIR:-target}/release/histnav" "$dest"
  elif [ -f "$spec" ] && [ -x "$spec" ]; then
    echo "== $side: the binary $spec" >&2
    cp "$spec" "$dest"
  else
    local sha
    sha="$(git rev-parse --verify --quiet "$spec^{commit}")" \
      || { echo "speed-compare: '$spec' is neither a git revision nor an executable file" >&2; exit 2; }
    local wt="$work/src-$side"
    git worktree remove --force "$wt" > /dev/null 2>&1 || rm -rf "$wt"
    git worktree add --detach "$wt" "$sha" > /dev/null
    worktrees+=("$wt")
    echo "== $side: $(git log -1 --format='%h %s' "$sha" | cut -c1-80)" >&2
    (cd "$wt" && CARGO_TARGET_DIR="$work/target" cargo build --release --locked --bin histnav >&2)
    cp "$work/target/release/histnav" "$dest"
  fi
}

binary_of old "$1"
binary_of new "${2:-}"

# Runs a command with its output kept in a log, shown only when it fails.
quiet() {
  "$@" > "$work/out/last.log" 2>&1 || {
    local rc=$?
    echo "speed-compare: this failed (exit $rc): $*" >&2
    tail -20 "$work/out/last.log" >&2
    exit 1
  }
}

# Steps in a results file (every episode's).
# (histnav writes one `"steps": N` per episode; the summary's keys are named otherwise.)
steps_of() { grep -o '"steps": *[0-9]*' "$1" | awk -F: '{ n += $2 } END { print n + 0 }'; }

# Behaviour: the same runs, the same bytes.
same=1
verdict=()
for p in ${same_policies//,/ }; do
  for side in old new; do
    bin="$work/histnav-$side"
    quiet "$bin" run --episodes "$same_episodes" --policy "$p" --resolution "$resolution" --threads 2 \
      --out "$work/out/same-$p-$side.json"
  done
  if cmp -s "$work/out/same-$p-old.json" "$work/out/same-$p-new.json"; then
    verdict+=("$p identical")
  else
    verdict+=("$p DIFFERENT")
    same=0
  fi
done

# One core: the last one, so the first stays for the machine's own work.
pin=()
if command -v taskset > /dev/null && [ "$(nproc)" -gt 1 ]; then pin=(taskset -c "$(($(nproc) - 1))"); fi
times_old=() times_new=()
for r in $(seq 1 "$rounds"); do
  # Who goes first alternates too, so a machine slowing down or warming up over a round
  # does not favour one side.
  order="old new"
  [ $((r % 2)) = 0 ] && order="new old"
  for side in $order; do
    bin="$work/histnav-$side"
    t0="$(date +%s.%N)"
    quiet "${pin[@]+"${pin[@]}"}" "$bin" run --episodes "$episodes" --policy "$policy" --resolution "$resolution" \
      --threads 1 --out "$work/out/timed-$side.json"
    t1="$(date +%s.%N)"
    secs="$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", b - a }')"
    if [ "$side" = old ]; then times_old+=("$secs"); else times_new+=("$secs"); fi
  done
  echo "round $r of $rounds: old ${times_old[-1]} s, new ${times_new[-1]} s" >&2
done
steps_old="$(steps_of "$work/out/timed-old.json")"
steps_new="$(steps_of "$work/out/timed-new.json")"

# Instructions per step under cachegrind (sha256 apart: valgrind hides the CPU's SHA
# instructions, so the sha2 crate runs its portable code there, far slower than natively).
count() {
  local side="$1" bin="$work/histnav-$1" cg="$work/out/cachegrind-$1"
  valgrind --tool=cachegrind --cache-sim=no --cachegrind-out-file="$cg" "$bin" run --episodes "$count_episodes" \
    --policy "$policy" --resolution "$resolution" --threads 1 --out "$work/out/count-$side.json" > /dev/null 2>&1
  # "N (P%)  file:function" lines: the program's total, and every sha2 function's — every
  # one, however small (--threshold=0): by default cg_annotate leaves out functions under
  # 0.1 % of the total, and a build that runs fewer instructions brings small sha2
  # functions over that line, so the same sha256 work read as more.
  cg_annotate --threshold=0 "$cg" 2> /dev/null | awk '
    $2 ~ /^\(/ { n = $1; gsub(/,/, "", n)
                 if ($0 ~ /PROGRAM TOTALS/) total = n; else if ($0 ~ /sha2::/) sha += n }
    END { printf "%.0f %.0f\n", total, sha }'
}
counts=""
if [ "$count_episodes" != none ] && command -v valgrind > /dev/null && command -v cg_annotate > /dev/null; then
  echo "== counting instructions (cachegrind, $count_episodes)" >&2
  read -r ir_old sha_old < <(count old)
  read -r ir_new sha_new < <(count new)
  if [ "$ir_old" -gt 0 ] && [ "$ir_new" -gt 0 ] && [ -s "$work/out/count-old.json" ] && [ -s "$work/out/count-new.json" ]; then
    counts="$ir_old $sha_old $(steps_of "$work/out/count-old.json") $ir_new $sha_new $(steps_of "$work/out/count-new.json")"
  else
    echo "== the cachegrind runs failed: instructions not counted" >&2
  fi
elif [ "$count_episodes" != none ]; then
  echo "== no valgrind here: instructions not counted" >&2
fi

cpu="$(lscpu 2> /dev/null | sed -n 's/^Model name: *//p' | head -1)"
echo "# speed-compare, $(date -u '+%Y-%m-%d %H:%M UTC'), ${cpu:-unknown CPU}, $(nproc) cores"
echo
echo "old: $1"
echo "new: ${2:-the working tree}"
echo "behaviour, $same_episodes at $resolution, results JSON byte for byte: ${verdict[*]}"
echo
echo "timed: \`histnav run --episodes $episodes --policy $policy --resolution $resolution --threads 1\`, one core, rounds alternating"
echo
# The table, from the rounds' seconds and each side's steps (awk reads them as data).
awk -v so="$steps_old" -v sn="$steps_new" -v to="${times_old[*]}" -v tn="${times_new[*]}" '
  # The median of the n numbers in the string s (sorted on a copy).
  function median(s,   a, n, i, j, t) {
    n = split(s, a, " ")
    for (i = 2; i <= n; i++) { t = a[i]; for (j = i - 1; j >= 1 && a[j] > t; j--) a[j + 1] = a[j]; a[j + 1] = t }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
  }
  function least(s,   a, n, i, m) {
    n = split(s, a, " "); m = a[1]
    for (i = 2; i <= n; i++) if (a[i] < m) m = a[i]
    return m
  }
  BEGIN {
    n = split(to, o, " "); split(tn, w, " ")
    print "| round | old steps/s | new steps/s |"; print "|---|---:|---:|"
    for (i = 1; i <= n; i++) printf "| %d | %.0f | %.0f |\n", i, so / o[i], sn / w[i]
    mo = so / median(to); mn = sn / median(tn); bo = so / least(to); bn = sn / least(tn)
    printf "| median | %.0f | %.0f |\n| best | %.0f | %.0f |\n\n", mo, mn, bo, bn
    printf "new / old: %.2fx (median), %.2fx (best)\n", mn / mo, bn / bo
  }'
if [ -n "$counts" ]; then
  read -r ir_o sha_o st_o ir_n sha_n st_n <<< "$counts"
  awk -v io="$ir_o" -v ho="$sha_o" -v so="$st_o" -v in_="$ir_n" -v hn="$sha_n" -v sn="$st_n" -v set="$count_episodes" 'BEGIN {
    po = (io - ho) / so; pn = (in_ - hn) / sn
    printf "\ninstructions per step under cachegrind (%s, sha256 apart): old %.3f M, new %.3f M, new / old %.3fx; ", set, po / 1e6, pn / 1e6, pn / po
    printf "sha256 (portable under valgrind) old %.3f M, new %.3f M\n", ho / so / 1e6, hn / sn / 1e6
  }'
fi
[ "$same" = 1 ] || { echo "speed-compare: the two builds behave differently (results in $work/out/same-*.json)" >&2; exit 1; }
