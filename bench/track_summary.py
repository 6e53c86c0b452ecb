"""Summarise a staf-track tracks.json: people per frame, tracks, track lengths, fragments.

    python -m bench.track_summary tracks.json [more.json ...]
"""

import json
import statistics
import sys
from collections import defaultdict


def summarise(path):
    document = json.loads(open(path).read())
    frames = document["frames"]
    seen = defaultdict(list)  # id -> frame indices it appears in
    for frame in frames:
        for person in frame["people"]:
            seen[person["id"]].append(frame["index"])
    lengths = [len(indices) for indices in seen.values()]
    # A track with a gap (frames where it was missing, then back) counts its extra pieces.
    gaps = sum(sum(1 for a, b in zip(i, i[1:]) if b - a > 1) for i in seen.values())
    return {
        "video": document["video"]["path"], "model": document["model"]["name"],
        "frames": len(frames),
        "people_per_frame": round(statistics.mean(len(f["people"]) for f in frames), 2),
        "tracks": len(seen),
        "median_track_length": statistics.median(lengths) if lengths else 0,
        "tracks_over_half_the_video": sum(n > len(frames) / 2 for n in lengths),
        "tracks_resumed_after_a_gap": gaps,
    }


if __name__ == "__main__":
    for argument in sys.argv[1:]:
        print(json.dumps(summarise(argument)))
