"""Where the network is good: accuracy against the person's size in network pixels.

Human labels only: every image of shared/data/labelled and of the held-out split of
train/coco is run as a photo at each of HEIGHTS, and each labelled person is scored by the
OKS of the decoded person that matches them best (and per keypoint type, the share of their
labelled keypoints placed within the OKS 0.5 distance). A person's size is their standing
height as staf_deploy.scale.person_sizes estimates it from their labelled limbs, times the
network input's scale: one labelled person gives one point per height. The limbs' shares of
a standing height are fitted on the training split of train/coco (people with every keypoint
labelled, upright). The band is the run of sizes around the best one where the mean OKS stays
within BAND_SHARE of the best; --record writes the curve, the band, the best size, the limbs'
shares and the ladder of heights into the model card's `scale` entry, where the runtime reads
them (staf_deploy.scale chooses heights by the curve).

    python -m bench scale_band [--models M.onnx] [--record]
"""

import datetime
import json
from pathlib import Path

import cv2
import numpy as np

from .common import DATA, MODELS, add_record, machine, machine_line, table

TITLE = "Accuracy by person size"
HEIGHTS = (152, 192, 232, 296, 368, 464, 576, 720, 896)  # the ladder: 1.25x a rung
SIZE_BINS = 2.0 ** np.arange(3.5, 10.01, 0.5)  # network pixels, edges
BAND_SHARE = 0.9
MIN_PEOPLE = 10  # a size bin with fewer (person, height) points is left out of the band and curve
# The limbs a size is estimated from, by COCO-17 name: the torso's sides and widths, the arms'
# and legs' segments, the head's width.
SIZE_LIMBS = [("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"),
              ("left_shoulder", "left_hip"), ("right_shoulder", "right_hip"),
              ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),
              ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),
              ("left_hip", "left_knee"), ("right_hip", "right_knee"),
              ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
              ("left_ear", "right_ear"), ("left_eye", "right_eye")]
KEYPOINT_GROUPS = {"head": ("nose", "left_eye", "right_eye", "left_ear", "right_ear"),
                   "shoulders": ("left_shoulder", "right_shoulder"),
                   "elbows": ("left_elbow", "right_elbow"), "wrists": ("left_wrist", "right_wrist"),
                   "hips": ("left_hip", "right_hip"), "knees": ("left_knee", "right_knee"),
                   "ankles": ("left_ankle", "right_ankle")}


def add_arguments(parser):
    parser.add_argument("--models", nargs="+", default=[MODELS[0]], type=Path,
                        help="the models measured (default: Model I-B)")
    add_record(parser, "scale")


def unavailable():
    missing = [p for p in (DATA / "labelled", DATA / "train" / "coco") if not p.is_dir()]
    return f"missing {', '.join(map(str, missing))}" if missing else None


def size_limbs_17():
    from staf_deploy.coco import KEYPOINTS
    return np.array([[KEYPOINTS.index(a), KEYPOINTS.index(b)] for a, b in SIZE_LIMBS])


def fit_limb_shares(train_folder):
    """Each size limb's median length over a standing height, from the training split's
    people with all 17 keypoints labelled who stand (keypoints twice as tall as wide)."""
    from staf_export.image_labels import coco_split, read_coco

    images, by_image = read_coco(train_folder)
    limbs = size_limbs_17()
    shares = []
    for image in coco_split(images)[0]:
        for annotation in by_image.get(image["id"], []):
            points = np.asarray(annotation["keypoints"], np.float64).reshape(17, 3)
            if (points[:, 2] <= 0).any():
                continue
            height, width = np.ptp(points[:, 1]), np.ptp(points[:, 0])
            if height < 2 * width or height < 40:
                continue
            lengths = np.hypot(*(points[limbs[:, 0], :2] - points[limbs[:, 1], :2]).T)
            shares.append(lengths / height)
    return np.median(shares, axis=0), len(shares)


def validation_sets():
    from staf_export.validation import load_coco_held_out, load_labelled

    return {"labelled": load_labelled(DATA / "labelled"),
            "coco-held-out": load_coco_held_out(DATA / "train" / "coco")}


def person_points(model, heights, sets, shares):
    """One row per (labelled person, height): set, size in network pixels, best OKS, and per
    keypoint type whether it was labelled and placed within the OKS 0.5 distance."""
    from staf_deploy.coco import slots_of, to_coco17
    from staf_deploy.evaluation.coco import OKS_SIGMAS
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_deploy.scale import person_sizes
    from staf_deploy.step import network_input_size

    limbs = size_limbs_17()
    k2 = (2 * OKS_SIGMAS) ** 2
    rows = []
    trackers = {h: Tracker(TrackOptions(model=str(model), provider="cpu", height=h, stills=True,
                                        detect_shots=False, reidentify_by_appearance=False))
                for h in heights}
    slots = slots_of(trackers[heights[0]].card.skeleton.keypoints)
    for set_name, labelled in sets.items():
        by_image = {}
        for annotation in labelled.annotations:
            if annotation["num_keypoints"] > 0:
                by_image.setdefault(annotation["image_id"], []).append(annotation)
        for image in labelled.images:
            people = by_image.get(image["id"])
            if not people:
                continue
            frame = cv2.imread(str(image["path"]))
            truth = np.array([a["keypoints"] for a in people], np.float64).reshape(-1, 17, 3)
            sizes = person_sizes(truth, limbs, shares)
            areas = np.array([a["area"] for a in people])
            for height in heights:
                stride = trackers[height].card.stride
                scale = network_input_size(*frame.shape[:2], height, stride)[0]
                detections = trackers[height].track_frame(frame).detections
                guesses = to_coco17(detections.keypoints, slots)
                for truth_person, size, area in zip(truth, sizes, areas):
                    if size <= 0:
                        continue
                    seen = truth_person[:, 2] > 0
                    if len(guesses):
                        d2 = ((guesses[:, :, :2] - truth_person[None, :, :2]) ** 2).sum(-1)
                        ks = np.exp(-d2 / (2 * max(area, 1.0) * k2)) * (guesses[:, :, 2] > 0)
                        oks = ks[:, seen].mean(axis=1)
                        best = int(np.argmax(oks))
                        best_oks, placed = float(oks[best]), ks[best] >= 0.5
                    else:
                        best_oks, placed = 0.0, np.zeros(17, bool)
                    rows.append({"set": set_name, "height": height, "size": float(size * scale),
                                 "oks": best_oks, "seen": seen, "placed": placed & seen})
    return rows


def curve(rows):
    """Per size bin: people, mean OKS, and per keypoint group the share placed."""
    from staf_deploy.coco import KEYPOINTS

    groups = {name: [KEYPOINTS.index(k) for k in keys] for name, keys in KEYPOINT_GROUPS.items()}
    sizes = np.array([r["size"] for r in rows])
    bins = []
    for lo, hi in zip(SIZE_BINS, SIZE_BINS[1:]):
        inside = [r for r, s in zip(rows, sizes) if lo <= s < hi]
        if not inside:
            continue
        seen = np.array([r["seen"] for r in inside])
        placed = np.array([r["placed"] for r in inside])
        bins.append({"from": float(lo), "to": float(hi), "people": len(inside),
                     "mean_oks": float(np.mean([r["oks"] for r in inside])),
                     "placed": {name: float(placed[:, ks].sum() / max(seen[:, ks].sum(), 1))
                                for name, ks in groups.items()}})
    return bins


def band_of(bins, share=BAND_SHARE, min_people=MIN_PEOPLE):
    """(low, high, best) in network pixels: the bins around the best-scoring one (mean OKS
    over 3 neighbouring bins, bins of min_people or more) that stay within `share` of it."""
    usable = [b for b in bins if b["people"] >= min_people]
    oks = np.array([b["mean_oks"] for b in usable])
    smooth = np.convolve(np.pad(oks, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    peak = int(np.argmax(smooth))
    low = high = peak
    while low > 0 and smooth[low - 1] >= share * smooth[peak]:
        low -= 1
    while high < len(usable) - 1 and smooth[high + 1] >= share * smooth[peak]:
        high += 1
    best = float(np.sqrt(usable[peak]["from"] * usable[peak]["to"]))
    return float(usable[low]["from"]), float(usable[high]["to"]), best, smooth.tolist()


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    for result in results:
        for set_name, bins in result["curves"].items():
            middle = [np.sqrt(b["from"] * b["to"]) for b in bins]
            left.plot(middle, [b["mean_oks"] for b in bins], marker="o",
                      label=f"{result['model']}: {set_name}")
        low, high = result["band"][:2]
        left.axvspan(low, high, alpha=0.12, color="green")
    left.set(xscale="log", xlabel="person height in network pixels", ylabel="mean best OKS",
             title="Accuracy by person size (human labels; band shaded)")
    left.legend(fontsize=8)
    bins = results[0]["curves"]["all"]
    middle = [np.sqrt(b["from"] * b["to"]) for b in bins]
    for group in KEYPOINT_GROUPS:
        right.plot(middle, [b["placed"][group] for b in bins], marker=".", label=group)
    right.set(xscale="log", xlabel="person height in network pixels",
              ylabel="share of labelled keypoints within OKS 0.5",
              title=f"Per keypoint type, {results[0]['model']}, both sets")
    right.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def run(args):
    shares, fitted_on = fit_limb_shares(DATA / "train" / "coco")
    print(f"limb shares of a standing height fitted on {fitted_on} people of train/coco's "
          f"training split: " + ", ".join(f"{a[:6]}-{b[:6]} {s:.3f}"
                                          for (a, b), s in zip(SIZE_LIMBS, shares)))
    sets = validation_sets()
    results = []
    for model in args.models:
        rows = person_points(model, HEIGHTS, sets, shares)
        curves = {name: curve([r for r in rows if r["set"] == name]) for name in sets}
        curves["all"] = curve(rows)
        low, high, best, smooth = band_of(curves["all"])
        results.append({"model": Path(model).name, "curves": curves,
                        "band": [low, high, best], "people_points": len(rows)})
        print(f"{Path(model).name}: {len(rows)} (person, height) points; best at {best:.0f} "
              f"network px, band {low:.0f}-{high:.0f} (mean OKS within {BAND_SHARE:.0%} of the "
              f"best)")
        for b in curves["all"]:
            print(f"  {b['from']:6.0f}-{b['to']:<6.0f} {b['people']:4d} people  mean OKS "
                  f"{b['mean_oks']:.3f}  "
                  + " ".join(f"{g} {v:.2f}" for g, v in b["placed"].items()))
        if args.record:
            record_scale(model, scale_entry(shares, curves["all"], results[-1]["band"]))
    return {"limb_shares": dict(zip([f"{a}-{b}" for a, b in SIZE_LIMBS], shares.tolist())),
            "fitted_on_people": fitted_on, "heights": list(HEIGHTS), "results": results}


def scale_entry(shares, bins, band):
    """The model card's `scale` entry from the fitted limb shares and the measured curve."""
    low, high, best = band
    return {"size_limbs": [list(pair) for pair in SIZE_LIMBS],
            "limb_per_height": [round(float(s), 4) for s in shares],
            "person_height_band": [round(low), round(high)], "best_person_height": round(best),
            "heights": list(HEIGHTS),
            "accuracy_by_size": [[round(float(np.sqrt(b["from"] * b["to"])), 1),
                                  round(b["mean_oks"], 3)] for b in bins
                                 if b["people"] >= MIN_PEOPLE],
            "measured": {"ground_truth": "human labels: shared/data/labelled and the held-out "
                                         "split of train/coco",
                         "command": "python -m bench scale_band --record",
                         "date": datetime.date.today().isoformat(),
                         "machine": machine_line(machine()),
                         "points_by_size": [b["people"] for b in bins]}}


def record_scale(path, scale):
    """Store the `scale` entry, which the runtime reads, in the model card at `path`."""
    import onnx
    from staf_deploy.atomic import AtomicOutput
    from staf_deploy.card import CARD_KEY

    model = onnx.load(str(path))
    entry = next(p for p in model.metadata_props if p.key == CARD_KEY)
    card = json.loads(entry.value)
    card["scale"] = scale
    entry.value = json.dumps(card)
    with AtomicOutput(path) as temporary:
        onnx.save(model, temporary)


def section(figures, out):
    lines = [f"Human labels: shared/data/labelled and the held-out split of train/coco, each "
             f"image a photo at heights {', '.join(map(str, figures['heights']))}. A person's "
             f"size is their standing height estimated from their labelled limbs (the limbs' "
             f"shares fitted on {figures['fitted_on_people']} people of the training split), in "
             f"network pixels; each labelled person is one point per height, scored by the OKS of "
             f"the decoded person that matches them best.", ""]
    for result in figures["results"]:
        low, high, best = result["band"]
        lines += [f"**{result['model']}**: best at {best:.0f} network px; band {low:.0f}-"
                  f"{high:.0f} px (mean OKS within {BAND_SHARE:.0%} of the best).", "",
                  table(["size (px)", "points", "mean OKS", *KEYPOINT_GROUPS],
                        [[f"{b['from']:.0f}-{b['to']:.0f}", b["people"], f"{b['mean_oks']:.3f}"]
                         + [f"{b['placed'][g]:.2f}" for g in KEYPOINT_GROUPS]
                         for b in result["curves"]["all"]]), ""]
    plot(figures["results"], out / "accuracy_by_person_size.png")
    return lines + ["![accuracy by person size](accuracy_by_person_size.png)", ""]
