"""Shot-change detection on the shared clips, synthetic cuts and synthetic non-cuts.

For each case: the detected cuts against the true ones, the largest change between two frames
of one shot, the largest ratio of such a change to the mean of the frames before it, and the
smallest change and ratio of a true cut. These ground ShotChangeDetector's thresholds.

    python -m bench.experiments.shot_detection [--json FILE]

Found (docs/shot_detection.json): with min_change 0.19, adaptive_ratio 2.0 and a window of 8
frames (ShotChangeDetector's defaults), all 57 scored cases are right: no cut found inside a
shot under gain steps and ramps, flares, shake, a passing occluder or fast pans, and every true
cut found. A cut between two parts of one fixed-camera clip is invisible to a content detector
(listed, not scored).
"""

import argparse
import json
from pathlib import Path

import cv2

from bench.common import DATA
from staf_deploy.video import ShotChangeDetector
from tests import synthetic_footage as synthetic


def cases():
    """(name, frames, true cut indices), real clips first."""
    vtest = synthetic.read_frames(DATA / "vtest.avi", 795)
    cam01 = synthetic.read_frames(DATA / "cam01.mp4", 100)
    cam02 = synthetic.read_frames(DATA / "cam02.mp4", 100)
    kite = cv2.imread(str(DATA / "kite.jpg"))
    solvay = cv2.imread(str(DATA / "Solvay_conference_1927_Version2_1280x881.jpg"))
    person = cv2.imread(str(DATA / "person.jpg"))
    yield "vtest.avi (all)", vtest, []
    yield "cam01.mp4 (all)", cam01, []
    yield "cam02.mp4 (all)", cam02, []
    short = {"vtest": vtest[100:130], "cam01": cam01[:30], "cam02": cam02[40:70]}
    for name, frames in short.items():
        for gain in (0.75, 0.8, 1.2, 1.25):
            yield f"{name} gain step x{gain}", synthetic.gain_step(frames, gain), []
            yield f"{name} gain ramp to x{gain} over 5", synthetic.gain_ramp(frames, gain), []
        yield f"{name} moving flare r200", synthetic.moving_flare(frames), []
        yield f"{name} flare r200 appearing", synthetic.moving_flare(frames, appear_at=15), []
        yield f"{name} shake 3% 3deg", synthetic.shaken(frames), []
        yield f"{name} shake 3% 3deg from still", synthetic.shaken(frames, start=15), []
        yield f"{name} occluder to 60% width", synthetic.passing_occluder(frames, person), []
    yield "pan over kite 4%/frame", synthetic.pan(kite, 40), []
    yield "pan over Solvay 8%/frame", synthetic.pan(solvay, 12, speed=0.08), []
    clips = [("vtest", vtest[:15]), ("cam01", cam01[:15]), ("cam02", cam02[:15]),
             ("kite pan", synthetic.pan(kite, 15)), ("Solvay pan", synthetic.pan(solvay, 15))]
    for i, (name_a, a) in enumerate(clips):
        for name_b, b in clips[i + 1:]:
            yield (f"cut {name_a} -> {name_b}", *synthetic.concatenation(a, b))
    yield ("cut within Solvay pan (jump)",
           *synthetic.concatenation(synthetic.pan(solvay, 10), synthetic.pan(solvay, 10, start=20)))
    # A jump along a pan over an almost featureless sky changes little but the kite's place.
    yield ("kite pan jump, mostly sky (not scored)",
           *synthetic.concatenation(synthetic.pan(kite, 10), synthetic.pan(kite, 10, start=20)))
    yield ("cut vtest -> cam01 under gain ramp",
           synthetic.gain_ramp(synthetic.concatenation(vtest[:15], cam01[:15])[0], 1.25, over=10),
           [15])
    yield ("cut shaken cam01 -> shaken cam02",
           *synthetic.concatenation(synthetic.shaken(cam01[:15]), synthetic.shaken(cam02[:15])))
    # Two far-apart parts of one fixed-camera clip share their whole background: not a cut that
    # a content detector can see (listed to say so, not scored).
    yield ("same camera, 80 frames apart: cam01 0-14 -> 80-94 (not scored)",
           *synthetic.concatenation(cam01[:15], cam01[80:95]))
    yield ("same camera, 700 frames apart: vtest 0-14 -> 700-714 (not scored)",
           *synthetic.concatenation(vtest[:15], vtest[700:715]))


def measure(frames, cuts):
    detector = ShotChangeDetector()
    detected, inside, at_cuts = [], [], []
    for index, frame in enumerate(frames):
        recent = list(detector._recent)
        baseline = sum(recent) / len(recent) if recent else 0.0
        if detector.update(frame):
            detected.append(index)
        ratio = detector.distance / baseline if baseline > 0 else float("inf")
        if index == 0:
            continue
        (at_cuts if index in cuts else inside).append((detector.distance, ratio))
    return {"true_cuts": cuts, "detected": detected,
            "max_change_inside": max(d for d, _ in inside),
            "max_ratio_inside": max(r for d, r in inside if d >= detector.min_change)
            if any(d >= detector.min_change for d, _ in inside) else None,
            "min_change_at_cut": min((d for d, _ in at_cuts), default=None),
            "min_ratio_at_cut": min((r for _, r in at_cuts), default=None)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    detector = ShotChangeDetector()
    print(f"min_change {detector.min_change}, adaptive_ratio {detector.adaptive_ratio}, "
          f"window {detector.window}")
    print(f"{'case':<62}{'ok':>4}{'max in':>8}{'ratio':>7}{'cut':>7}{'ratio':>7}")
    rows = []
    for name, frames, cuts in cases():
        row = {"case": name, **measure(frames, cuts)}
        row["ok"] = row["detected"] == cuts
        rows.append(row)

        def number(value, digits=3):
            return f"{value:.{digits}f}" if value is not None else "-"
        print(f"{name:<62}{'yes' if row['ok'] else 'NO':>4}{number(row['max_change_inside']):>8}"
              f"{number(row['max_ratio_inside'], 1):>7}{number(row['min_change_at_cut']):>7}"
              f"{number(row['min_ratio_at_cut'], 1):>7}")
    scored = [r for r in rows if "not scored" not in r["case"]]
    print(f"{sum(r['ok'] for r in scored)} of {len(scored)} scored cases right")
    if args.json:
        args.json.write_text(json.dumps({"min_change": detector.min_change,
                                         "adaptive_ratio": detector.adaptive_ratio,
                                         "window": detector.window, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
