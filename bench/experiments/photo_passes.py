"""How a photo's passes are combined: pick the pass that fits the people, or average its fields
with the cheap first pass's (and mirror images'), on the whole photo or on a chip around the
people, each within the same budget of network pixels.

Every variant runs the same first pass at 192 (Tracker.first_pass) and chooses the fitting
height from the model card's accuracy-by-size curve among the heights its budget leaves; they
differ in what they average:
- "fitted": the fitting pass alone, mirrored too where the budget pays for both;
- "fitted + first": that, averaged with the first pass's fields (already paid for);
- "fitted + first, both mirrored": the first pass mirrored too (0.27x more), the fitting height
  from what is left, mirrored where that pays; all averaged;
- "fitted + its neighbours + first, on the whole photo": the main pass, a rung above the
  fitting height where the budget pays (PHOTO_RUNGS_FINER), then the ladder's rungs next to it
  (one above, one below, two above, ...) while the budget pays; all averaged with the first
  pass on the main pass's grid;
- "... two rungs off": the same, the rungs two off the main height bought first (a wider
  spread of scales, as --multi-scale's 2x apart);
- "... weighted by predicted accuracy": each pass's fields weighted by the mean OKS the card's
  curve predicts at its height for the people found;
- "the same, ... mirrored": some of those passes run on the mirror image instead (the same
  cost; flip-test averaging's other view bought with the budget). "The fitting pass
  mirrored" (the first pass after the first; its first neighbour where the main height is
  the first pass's) "a rung finer" is the default, Tracker._photo_fields; "at the height
  that fits" and "two rungs finer" set PHOTO_RUNGS_FINER to 0 (stop 36's default) and 2;
- "on the chip around the people": the passes after the first run only on the box around the
  people the first pass found, grown by 0.3 of its longer side, so that the budget buys more
  of them (counted by the chip's share of the photo's pixels: AutoFocus's idea); their fields
  are averaged with the first pass's where they lie. None mirrored.
Ground truth: human labels, pooled OKS AP (bench.labelled's detector, each image a photo). The
training split of train/coco (504 images, 1126 people; Model I-B ships the pretrained
network's weights, not trained on it here, though that network may have seen its COCO
train2017 photos) is the set to choose on: it is seven times the size of the others, on which
trivial changes move AP by 2-3 points. shared/data/labelled and the held-out split of
train/coco are reported beside it.

    python -m bench.experiments.photo_passes [--budget 2] [--variants NAME ...] [--sets ...]
        [--json F]

Found (docs/photo_passes.log and .json, 2026-12-22, a 2-core AMD EPYC, budget 2), AP on the
training split / labelled / held-out split:

| variant | training | labelled | held-out |
|---|---|---|---|
| fixed 368 (the old default) | 43.1 | 32.4 | 43.1 |
| fitted | 46.5 | 33.7 | 43.0 |
| fitted + first | 47.9 | 34.1 | 46.5 |
| fitted + first, both mirrored | 45.5 | 34.1 | 44.9 |
| fitted + its neighbours + first, on the whole photo | 49.0 | 35.3 | 46.8 |
| ... two rungs off | 48.4 | 34.1 | 46.3 |
| ... weighted by predicted accuracy | 48.8 | 37.0 | 45.9 |
| ... the neighbours mirrored | 49.0 | 33.6 | 46.6 |
| ... every other pass mirrored | 48.9 | 33.6 | 46.7 |
| ... the fitting pass mirrored, at the height that fits | 48.4 | 35.1 | 47.2 |
| **... the fitting pass mirrored, a rung finer (the default)** | **48.4** | **36.9** | **48.4** |
| ... the fitting pass mirrored, two rungs finer | 48.5 | 35.1 | 47.7 |
| on the chip, grown by 0.3 | 46.1 | 35.5 | 46.9 |
| fixed 368 --multi-scale --flip (about 10x the time; the run before, its code unchanged) | 53.5 | 36.2 | 50.9 |

Averaging the passes beats picking one; spending the budget on the whole photo beats spending
it on a chip around the people (the chip's AP50 falls: the passes after the first no longer
see the people the first pass missed). Averaged with the coarse first pass, the main pass does
better a rung above the height that fits the people alone (the curve is one pass's): 36.9
against 35.1 on labelled, 48.4 against 47.2 on held-out, the same 48.4 on the training split,
whose small people mostly want more than the budget pays for, so that the rung above is
seldom affordable there. With that rung, running no pass mirrored (or the neighbours) leads by
0.6 on the training split and trails by 1.6 on both other sets: over the three sets' 1344
people, 0.2 for no mirroring, within the noise; the mirrored main pass stays, as it gives
every photo both views. The distance to --multi-scale
--flip is 5.1 AP on the training split, 2.5 on held-out, and labelled is above it.
"""

import argparse
import itertools
import json
from dataclasses import replace

import numpy as np

from bench.common import DATA
from staf_deploy import pipeline
from staf_deploy.pipeline import Tracker
from staf_deploy.scale import cost, fitting_height
from staf_deploy.step import average_fields, network_input_size


def fitted(tracker, frame, with_first=False, budget_for_first=1):
    """The fitting pass, mirrored where the budget pays for both; with the first pass's
    fields (itself mirrored when budget_for_first is 2) where `with_first`."""
    default = tracker.card.default_height
    first = tracker.first_pass(frame)
    runs = [first.fields]
    if budget_for_first == 2:
        runs = [tracker.network(frame, first.height, fresh=True, flip=True)]
    left = tracker.options.budget - budget_for_first * cost(first.height, default)
    affordable = [h for h in tracker.scale.heights if cost(h, default) <= left] or [first.height]
    height = fitting_height(first.sizes, tracker._scale_per_height(frame.shape), tracker.scale,
                            affordable) or max(affordable)
    fitting = tracker.network(frame, height, fresh=True, flip=2 * cost(height, default) <= left)
    return [fitting] + (runs if with_first else [])


def weighted(tracker, frame):
    """The passes on the whole photo, each weighted by the mean OKS the card's curve predicts at its
    height for the people the first pass found (equal where it found no one)."""
    first = tracker.first_pass(frame)
    heights = tracker.photo_heights(first, frame.shape)
    runs = [first.fields if h == first.height else tracker.network(frame, h, fresh=True)
            for h in heights]
    if first.height not in heights:
        runs, heights = runs + [first.fields], heights + [first.height]
    sizes = first.sizes[first.sizes > 0]
    per_height = tracker._scale_per_height(frame.shape)
    weights = [tracker.scale.accuracy(sizes * h * per_height).mean() + 1e-3 if len(sizes)
               else 1.0 for h in heights]
    return average_fields(runs, weights)


def with_globals(base, **values):
    """The variant `base` with some of staf_deploy.pipeline's names set."""
    def variant(tracker, frame):
        saved = {name: getattr(pipeline, name) for name in values}
        vars(pipeline).update(values)
        try:
            return base(tracker, frame)
        finally:
            vars(pipeline).update(saved)
    return variant


def mirroring(which):
    """The default with the n-th of its passes after the first pass (n = 0: the fitting pass,
    unless that is the first pass's height) run on the mirror image where `which(n)`, plain
    where not: the same cost, another view of the photo."""
    def variant(tracker, frame):
        count = itertools.count()
        tracker._fresh_pass = lambda frame, height, mirrored: Tracker._fresh_pass(
            tracker, frame, height, which(next(count)))
        try:
            return DEFAULT(tracker, frame)
        finally:
            del tracker._fresh_pass
    return variant


def people_chip(keypoints, frame_shape, margin):
    """The chip (x0, y0, x1, y1: source pixels, x1 and y1 past the end) around the found
    keypoints of all (N, K, 3) poses, grown on every side by `margin` of its longer side and
    clipped to the frame; the whole frame where there are none."""
    height, width = frame_shape[:2]
    found = keypoints[keypoints[..., 2] > 0][:, :2] if len(keypoints) else np.zeros((0, 2))
    if len(found) == 0:
        return 0, 0, width, height
    low, high = found.min(axis=0), found.max(axis=0)
    grow = margin * max(float((high - low).max()), 1.0)
    x0, y0 = np.maximum(np.floor(low - grow), 0).astype(int)
    x1, y1 = np.minimum(np.ceil(high + grow) + 1, (width, height)).astype(int)
    return int(x0), int(y0), int(x1), int(y1)


def frame_grid(frame_shape, height, stride):
    """(source pixels per cell, (rows, columns)) of a whole frame's fields at input `height`."""
    scale, (h, w), _ = network_input_size(*frame_shape[:2], height, stride)
    return stride / scale, (-(-h // stride), -(-w // stride))


def on_chip(margin):
    """The default's passes after the first run only on the chip around the people the first
    pass found (people_chip), so that the budget, counted by the chip's share of the photo's
    pixels, buys more of them; averaged with the first pass's fields where they lie."""
    def variant(tracker, frame):
        first = tracker.first_pass(frame)
        poses = tracker.decoder(first.fields.heatmaps, first.fields.pafs)
        x0, y0, x1, y1 = people_chip(first.fields.to_source(poses.keypoints, frame.shape),
                                     frame.shape, margin)
        share = (x1 - x0) * (y1 - y0) / (frame.shape[0] * frame.shape[1])
        options, spent = tracker.options, cost(first.height, tracker.card.default_height)
        tracker.options = replace(options, budget=spent + (options.budget - spent) / share)
        try:
            heights = tracker.photo_heights(first, frame.shape)
        finally:
            tracker.options = options
        if not heights:
            return first.fields
        runs = []
        for height in heights:
            if height != first.height:
                scale = network_input_size(*frame.shape[:2], height, tracker.card.stride)[0]
                fields = tracker.network(frame[y0:y1, x0:x1], max(1, round((y1 - y0) * scale)),
                                         fresh=True, flip=False)
                runs.append(replace(fields, origin=(x0, y0)))
        return average_fields(runs + [first.fields],
                              grid=frame_grid(frame.shape, heights[0], tracker.card.stride))
    return variant


def averaged(runs_of):
    return lambda tracker, frame: average_fields(runs_of(tracker, frame))


DEFAULT = Tracker._photo_fields
NONE_MIRRORED = mirroring(lambda n: False)
VARIANTS = {"fitted": averaged(fitted),
            "fitted + first": averaged(lambda t, f: fitted(t, f, with_first=True)),
            "fitted + first, both mirrored": averaged(
                lambda t, f: fitted(t, f, True, budget_for_first=2)),
            "fitted + its neighbours + first, on the whole photo": NONE_MIRRORED,
            "fitted + neighbours two rungs off + first, on the whole photo": with_globals(
                NONE_MIRRORED, PHOTO_NEIGHBOURS=(2, -2, 1, -1, 3, -3)),
            "the whole photo's passes weighted by predicted accuracy": weighted,
            "the same, the neighbours mirrored": mirroring(lambda n: n > 0),
            "the same, every other pass mirrored": mirroring(lambda n: n % 2 == 1),
            "the same, the fitting pass mirrored, at the height that fits": with_globals(
                DEFAULT, PHOTO_RUNGS_FINER=0),
            "the same, the fitting pass mirrored, a rung finer": DEFAULT,
            "the same, the fitting pass mirrored, two rungs finer": with_globals(
                DEFAULT, PHOTO_RUNGS_FINER=2),
            "on the chip around the people, grown by 0.3": on_chip(0.3)}


# Fixed heights beside them, to measure against (Tracker._photo_fields does not run for these).
REFERENCES = {"fixed 368 (the old default)": {"height": 368},
              "fixed 368 --multi-scale --flip": {"height": 368, "multi_scale": True,
                                                 "flip": True}}


def load_sets(names):
    from bench.labelled import load_labelled
    from staf_export import validation

    coco = DATA / "train" / "coco"
    loaders = {"labelled": load_labelled,
               "coco-held-out": lambda: validation.load_coco_held_out(coco),
               "coco-training": lambda: validation.load_coco_training(coco)}
    return {name: loaders[name]() for name in names}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=2.0)
    parser.add_argument("--variants", nargs="+", choices=[*VARIANTS, *REFERENCES],
                        default=[*VARIANTS, *REFERENCES])
    parser.add_argument("--sets", nargs="+", default=["coco-training", "labelled", "coco-held-out"],
                        choices=["coco-training", "labelled", "coco-held-out"])
    parser.add_argument("--json", type=str)
    args = parser.parse_args()

    from bench.labelled import StafDetector, results_of
    from staf_deploy.evaluation import coco
    from staf_deploy.pipeline import TrackOptions

    sets = load_sets(args.sets)
    rows = []
    for name in args.variants:
        Tracker._photo_fields = VARIANTS.get(name, DEFAULT)
        detector = StafDetector(name, TrackOptions(provider="cpu", budget=args.budget,
                                                   detect_shots=False,
                                                   reidentify_by_appearance=False,
                                                   **REFERENCES.get(name, {})))
        row = {"variant": name}
        for set_name, labelled in sets.items():
            results, seconds = results_of(detector, labelled.images)
            figures = coco.evaluate(labelled.images, labelled.annotations, results)
            row[set_name] = {k: figures[k] for k in ("AP", "AP50", "AR")}
            row[set_name]["ms_per_image"] = 1000 * seconds
        rows.append(row)
        print(f"{name}\n    " + "".join(f"{s}: AP {row[s]['AP']:5.1f} AR {row[s]['AR']:5.1f} "
                                       f"{row[s]['ms_per_image']:4.0f} ms  " for s in sets),
              flush=True)
    Tracker._photo_fields = DEFAULT
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"budget": args.budget, "rows": rows}, out, indent=2)


if __name__ == "__main__":
    main()
