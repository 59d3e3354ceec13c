"""Reads every shipped trace with the official Python `mcap` reader (pip install mcap):
summary, statistics, every message, attachments; checks the counts agree and every
message payload is valid msgpack. Exit 1 on any problem. Used by .ci/run."""
import glob
import sys

import msgpack
from mcap.reader import make_reader

files = sorted(glob.glob(sys.argv[1] + "/*.mcap" if len(sys.argv) > 1 else "traces/*.mcap"))
if not files:
    sys.exit("no traces found")
# Every trace attaches its prompt templates (the third, similarity.txt, since the vlfm
# policy; format-1 traces have the first two).
PROMPTS_V1 = ["prompts/action_scores.txt", "prompts/verify.txt"]
PROMPTS = sorted(PROMPTS_V1 + ["prompts/similarity.txt"])
bad = 0
for path in files:
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        stats = summary.statistics
        n = 0
        topics = {}
        for schema, channel, message in r.iter_messages():
            msgpack.unpackb(message.data, raw=False)
            n += 1
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
        attachments = list(r.iter_attachments())
        ok = n == stats.message_count and stats.channel_count == len(summary.channels) and sorted(a.name for a in attachments) in (PROMPTS, PROMPTS_V1)
        ok = ok and "/histnav/header" in topics and "/histnav/footer" in topics
        # Format 2: a chunk holding frames holds nothing else (RGB with depth, semantics
        # alone), as the chunk indexes say.
        by_id = {c.id: c.topic for c in summary.channels.values()}
        groups = {"/histnav/frame/rgb": 1, "/histnav/frame/depth": 1, "/histnav/frame/semantic": 2}
        for ci in summary.chunk_indexes:
            kinds = {groups.get(by_id[c], 0) for c in ci.message_index_offsets}
            if any(t in groups for t in topics) and len(kinds) > 1:
                print(f"{path}: the chunk at byte {ci.chunk_start_offset} mixes frames with other messages")
                ok = False
        print(f"{path}: {n} messages (statistics: {stats.message_count}), {stats.chunk_count} chunks, "
              f"{len(attachments)} attachments, topics {sorted(topics)}: {'ok' if ok else 'MISMATCH'}")
        bad += not ok
print(f"{len(files) - bad} passed, {bad} failed")
sys.exit(1 if bad else 0)
