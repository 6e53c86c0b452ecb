"""Per clip: tracks, median track length and id switches, with and without re-acquisition.

Each variant tracks the whole clip with the same model:
- "re-acquisition" is the default (a lost tracklet is kept TrackerOptions.reacquire_seconds,
  2 s, and is matched again by predicted position or by looks);
- "no re-acquisition" is the tracker as it was before: a lost tracklet is kept 10 frames and
  matched again by position only.
Id switches and MOTA are scored against pseudo-ground-truth (bench/common.py; no human labels
exist for these clips) over the first 300 frames of vtest.avi and all of cam01 and cam02.

    python -m bench.experiments.reacquisition [--models M.onnx ...] [--clips vtest.avi ...]

Found (docs/reacquisition.json, the network run once and the tracker replayed on its fields):
on vtest.avi re-acquisition cuts the tracks from 47 to 31 and the id switches from 318 to 235
with Model II-B (MOTA 24.6 -> 25.0), from 59 to 38 and 365 to 342 with Model I-B (23.8 ->
24.0); on cam01 and cam02 (3 people, no id switch either way) it changes nothing. It is the
default.
"""

import argparse
import json
import statistics
from dataclasses import replace
from pathlib import Path

from bench.common import clip, default_model, kept_frames, pseudo_ground_truth, score
from staf_deploy.pipeline import Tracker, TrackOptions
from staf_deploy.video import open_video

CLIPS = {"vtest.avi": 795, "cam01.mp4": 100, "cam02.mp4": 100}


def variants(fps):
    default = TrackOptions()
    return {"re-acquisition": default,
            "no re-acquisition": replace(default, reidentify_by_appearance=False,
                                         tracker=replace(default.tracker,
                                                         reacquire_seconds=10 / fps))}


def summary(results):
    seen = {}
    for result in results:
        for person in result.people:
            seen[person.id] = seen.get(person.id, 0) + 1
    return {"frames": len(results),
            "people_per_frame": statistics.mean(len(r.people) for r in results),
            "tracks": len(seen), "median_track_length": statistics.median(seen.values())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", type=Path, default=[default_model()])
    parser.add_argument("--clips", nargs="+", choices=list(CLIPS), default=list(CLIPS))
    parser.add_argument("--json", type=Path, help="also save the rows here")
    args = parser.parse_args()
    rows = []
    print(f"{'clip':<11}{'model':<24}{'variant':<19}{'frames':>7}{'people':>7}{'tracks':>7}"
          f"{'median':>7}{'IDsw':>6}{'MOTA':>6}", flush=True)
    for name in args.clips:
        whole, scored = clip(name, CLIPS[name]), clip(name)
        info = open_video(whole.path).info()
        gt_results, card = pseudo_ground_truth(scored)
        for model in args.models:
            for variant, options in variants(info["fps"]).items():
                tracker = Tracker(replace(options, model=model, provider="cpu"))
                results = list(tracker.track(kept_frames(whole)))
                within = [r for r in results if r.index < scored.frames]
                figures = score(gt_results, within, info, card)
                row = {"clip": name, "model": model.name, "variant": variant,
                       "shot_changes": tracker.shot_changes, **summary(results),
                       "id_switches": figures["id_switches"], "mota": figures["mota"],
                       "scored_frames": len(within)}
                rows.append(row)
                print(f"{name:<11}{model.name:<24}{variant:<19}{row['frames']:>7}"
                      f"{row['people_per_frame']:>7.2f}{row['tracks']:>7}"
                      f"{row['median_track_length']:>7}{row['id_switches']:>6}"
                      f"{row['mota']:>6.1f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
