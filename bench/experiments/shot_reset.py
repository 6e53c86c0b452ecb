"""What a shot change costs the ids: keeping the tracklets for re-identification by looks
against dropping them, on a false cut (a reset forced in the middle of one shot) and a true
one (two clips with nobody in common, one after the other).

On the false cut the ideal is no new id after it; on the true cut it is no id on both sides.

    python -m bench.experiments.shot_reset [--model M.onnx] [--json F]

Found (docs/shot_reset.json, Model I-B): keeping the tracklets loses nothing at the true cut
(no id on both sides, kept or dropped) and keeps every id at the false one (no new id after it,
against 3 of 3 new when they are dropped), so a shot change keeps them by default
(TrackerOptions.keep_tracks_at_shot_change).
"""

import argparse
import json
from pathlib import Path

from bench.common import DATA, default_model
from staf_deploy.pipeline import Tracker, TrackOptions
from staf_deploy.tracks import TrackerOptions
from tests import synthetic_footage as synthetic


def cut_at(tracker, frames, cut):
    """The frames as (index, time, frame) at 25 fps, the tracker told of a shot change just
    before frame `cut` is taken."""
    for index, frame in enumerate(frames):
        if index == cut:
            tracker.shot_change()
        yield index, index / 25.0, frame


def run(model, frames, cut, keep):
    tracker = Tracker(TrackOptions(model=model, provider="cpu", detect_shots=False,
                                   tracker=TrackerOptions(keep_tracks_at_shot_change=keep)))
    before, after = set(), set()
    for result in tracker.track(cut_at(tracker, frames, cut)):
        (before if result.index < cut else after).update(p.id for p in result.people)
    return {"ids_before": len(before), "ids_after": len(after),
            "new_ids_after": len(after - before), "ids_on_both_sides": len(after & before)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=default_model())
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    cam02 = synthetic.read_frames(DATA / "cam02.mp4", 40)
    vtest = synthetic.read_frames(DATA / "vtest.avi", 40, start=200)
    cases = {"false cut (cam02, reset at frame 20)": (cam02, 20),
             "true cut (vtest 200-239 -> cam02 0-39)": synthetic.concatenation(vtest, cam02[:40])}
    rows = []
    for name, (frames, cut) in cases.items():
        cut = cut[0] if isinstance(cut, list) else cut
        for keep in (True, False):
            row = {"case": name, "tracklets at the cut": "kept" if keep else "dropped",
                   **run(args.model, frames, cut, keep)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
