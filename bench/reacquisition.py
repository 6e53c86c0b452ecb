"""Per clip: tracks, median track length and id switches, with and without re-acquisition.

The network runs once per clip and model; its fields are kept and the decoder and tracker are
replayed on them with each variant, so the variants see exactly the same fields:
- "re-acquisition" is the default TrackerOptions (a lost tracklet is kept reacquire_seconds,
  2 s, and is matched again by predicted position or by looks);
- "no re-acquisition" is the tracker as it was before: a lost tracklet is kept 10 frames and
  matched again by position only.
Id switches are scored against pseudo-ground-truth (no human labels exist for these clips):
Model I-B tracked with the default tracker at full rate and a larger input height
(bench/framerate.py's), over that script's frame ranges.

    python bench/reacquisition.py [--models M.onnx ...] [--clips vtest.avi ...] [--json F]
"""

import argparse
import json
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO))
import framerate  # noqa: E402
from staf_deploy.appearance import describe  # noqa: E402
from staf_deploy.pipeline import Tracker  # noqa: E402
from staf_deploy.results import FrameResult, Person  # noqa: E402
from staf_deploy.tracks import TrackerOptions  # noqa: E402
from staf_deploy.video import open_video  # noqa: E402

DATA = REPO.parent / "shared" / "data"
CLIPS = {"vtest.avi": 795, "cam01.mp4": 100, "cam02.mp4": 100}
SCORED = {clip.path.name: clip for clip in framerate.CLIPS}
SCORED["cam01.mp4"] = framerate.Clip(DATA / "cam01.mp4", 0, 100, 736)


def variants(fps):
    return {"re-acquisition": TrackerOptions(),
            "no re-acquisition": TrackerOptions(reacquire_seconds=10 / fps,
                                                reidentify_by_appearance=False)}


def network_pass(model, path, frames):
    """Every frame's fields (float16) with the frame's time, and the shot changes found."""
    tracker = Tracker(model, provider="cpu")
    source = open_video(path)
    kept = []
    for index, time, frame in source.frames(max_frames=frames):
        if tracker.shots.update(frame):
            tracker.network.reset()
            kept.append(None)  # a shot change before this frame
        fields = tracker.network(frame)
        kept.append((index, time, fields.heatmaps.astype(np.float16),
                     fields.pafs.astype(np.float16), fields.tafs.astype(np.float16),
                     fields.grid_to_source))
    return tracker, kept


def replay(tracker, kept, path, options):
    """The decoder and a fresh PoseTracker with `options` over the kept fields."""
    tracker.options = options
    tracker.poses = type(tracker.poses)(tracker.card["skeleton"], tracker.card["taf_links"],
                                        tracker.card["stride"], options)
    frames = open_video(path).frames(max_frames=sum(item is not None for item in kept))
    results, first = [], True
    for item in kept:
        if item is None:
            tracker.poses.shot_change()
            first = True
            continue
        index, time, heatmaps, pafs, tafs, grid_to_source = item
        _, _, frame = next(frames)
        tafs = None if first else tafs.astype(np.float32)
        first = False
        poses = tracker.decoder(heatmaps.astype(np.float32), pafs.astype(np.float32),
                                reweigh=None if tafs is None else tracker.poses.transitivity(tafs))
        keypoints = poses.keypoints.copy()
        found = keypoints[..., 2] > 0
        keypoints[..., :2] = (keypoints[..., :2] + 0.5) * grid_to_source - 0.5
        keypoints[~found] = 0
        np.clip(keypoints[..., 0], 0, frame.shape[1] - 1, out=keypoints[..., 0])
        np.clip(keypoints[..., 1], 0, frame.shape[0] - 1, out=keypoints[..., 1])
        looks = describe(frame, keypoints, tracker.appearance_parts) \
            if options.reidentify_by_appearance else None
        tracked = tracker.poses.step(poses.keypoints, poses.scores, tafs, time, looks)
        results.append(FrameResult(index=index, time=time, people=[
            Person(id=int(i), score=float(s), keypoints=k.astype(np.float32))
            for i, s, k in zip(tracked.ids, tracked.scores, keypoints) if i >= 0]))
    return results


def summary(results):
    seen = {}
    for result in results:
        for person in result.people:
            seen[person.id] = seen.get(person.id, 0) + 1
    return {"frames": len(results),
            "people_per_frame": statistics.mean(len(r.people) for r in results),
            "tracks": len(seen), "median_track_length": statistics.median(seen.values())}


def main():
    from staf_models import DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", type=Path, default=[DEFAULT_MODEL])
    parser.add_argument("--clips", nargs="+", choices=list(CLIPS), default=list(CLIPS))
    parser.add_argument("--no-id-switches", action="store_true",
                        help="skip the pseudo-ground-truth (and the id switches)")
    parser.add_argument("--json", type=Path, help="also save the rows here")
    args = parser.parse_args()
    rows = []
    print(f"{'clip':<11}{'model':<24}{'variant':<19}{'frames':>7}{'people':>7}{'tracks':>7}"
          f"{'median':>7}{'IDsw':>6}{'MOTA':>6}", flush=True)
    for name in args.clips:
        path = DATA / name
        info = open_video(path).info()
        scored = SCORED[name]
        gt = None if args.no_id_switches else framerate.pseudo_ground_truth(framerate.GT_MODEL,
                                                                            scored)
        for model in args.models:
            tracker, kept = network_pass(model, path, CLIPS[name])
            for variant, options in variants(info["fps"]).items():
                results = replay(tracker, kept, path, options)
                row = {"clip": name, "model": model.name, "variant": variant,
                       "shot_changes": sum(item is None for item in kept), **summary(results)}
                if gt is not None:
                    gt_results, card = gt
                    within = [r for r in results
                              if scored.start <= r.index < scored.start + scored.frames]
                    with tempfile.TemporaryDirectory() as folder:
                        figures = framerate.score(gt_results, within, info, card, folder)
                    row.update(id_switches=figures["id_switches"], mota=figures["mota"],
                               scored_frames=len(within))
                rows.append(row)
                print(f"{name:<11}{model.name:<24}{variant:<19}{row['frames']:>7}"
                      f"{row['people_per_frame']:>7.2f}{row['tracks']:>7}"
                      f"{row['median_track_length']:>7}{row.get('id_switches', '-'):>6}"
                      f"{row.get('mota', float('nan')):>6.1f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
