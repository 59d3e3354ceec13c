"""Failure causes per run, from `histnav run` results files (stdlib only):
successes, wrong stops (stop called away from the goal), timeouts (the step limit),
other ends (an error), fallbacks fired, verifications rejected, VLM replies unparseable.
Used by scripts/results.sh for docs/results.md.  python3 scripts/causes.py r1.json r2.json"""
import json
import os
import sys

print("| run | policy | n | SR | wrong stops | timeouts | other | fallbacks | rejections | unparseable | mean steps |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for path in sys.argv[1:]:
    r = json.load(open(path))
    eps, limit = r["episodes"], r["config"]["max_steps"]
    n = len(eps)
    succ = sum(e["success"] for e in eps)
    wrong = sum(e["called_stop"] and not e["success"] for e in eps)
    timeout = sum(not e["called_stop"] and e["steps"] >= limit for e in eps)
    other = n - succ - wrong - timeout
    fb = sum(e["fallbacks"] for e in eps)
    rej = sum(e["verifications_rejected"] for e in eps)
    unp = sum(e["vlm_parse"]["unparseable"] for e in eps)
    steps = sum(e["steps"] for e in eps) / max(n, 1)
    name = os.path.basename(path)[: -len(".json")]
    policy = eps[0]["policy"] if eps else "?"
    print(f"| {name} | {policy} | {n} | {succ / max(n, 1):.3f} | {wrong} | {timeout} | {other} | {fb} | {rej} | {unp} | {steps:.0f} |")
