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
- "fitted + its neighbours + first, on the whole photo": the fitting pass, then the ladder's
  rungs next to it (one above, one below, two above, ...) while the budget pays, none
  mirrored; all averaged with the first pass;
- "fitted + neighbours two rungs off + first, on the whole photo": the same, the rungs two off
  the fitting height bought first (a wider spread of scales, as --multi-scale's 2x apart);
- "the whole photo's passes weighted by predicted accuracy": each pass's fields weighted by the
  mean OKS the card's curve predicts at its height for the people found;
- "fitted + its neighbours + first, on the chip around the people" (the default,
  Tracker._photo_fields): the passes after the first run only on the box around the people it
  found, grown by 0.3 of its longer side (pipeline.people_chip), so that the budget buys more
  of them; their fields are averaged with the first pass's where they lie;
- the same with the box grown by 0.15 and by 0.5.
Ground truth: human labels, pooled OKS AP on shared/data/labelled and on the held-out split of
train/coco (bench.labelled's detector, each image a photo).

    python -m bench.experiments.photo_passes [--budget 2] [--variants NAME ...] [--json F]

Found (docs/photo_passes.log and .json, 2026-12-22, a 2-core AMD EPYC), AP on labelled/ /
held-out COCO at budget 2: fitted 33.7 / 43.0; fitted + first 34.1 / 46.5; both mirrored
34.1 / 44.9; its neighbours + first on the whole photo 34.4 / 47.0; two rungs off 34.6 / 46.9;
weighted by predicted accuracy 35.9 / 46.2; on the chip around the people 36.0 / 46.7 (grown
by 0.15: 35.3 / 46.5; by 0.5: 33.4 / 48.5). The chip is the default: 1.6 AP more on labelled/
(57 people) and 0.3 less on the held-out COCO split (161 people) than the same passes on the
whole photo; the margins move the two sets in opposite directions by more than that, so the
first choice, 0.3, stays. (Earlier runs, docs/photo_passes_*.log, averaged passes by resizing
each to the first's grid, not by where they lie: 0.2-0.7 AP lower.)
"""

import argparse
import json

from bench.common import DATA
from staf_deploy import pipeline
from staf_deploy.pipeline import Tracker
from staf_deploy.scale import cost, fitting_height
from staf_deploy.step import average_fields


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


def with_globals(**values):
    """The default (Tracker._photo_fields) with some of staf_deploy.pipeline's names set."""
    def variant(tracker, frame):
        saved = {name: getattr(pipeline, name) for name in values}
        vars(pipeline).update(values)
        try:
            return DEFAULT(tracker, frame)
        finally:
            vars(pipeline).update(saved)
    return variant


def averaged(runs_of):
    return lambda tracker, frame: average_fields(runs_of(tracker, frame))


DEFAULT, CHIP = Tracker._photo_fields, pipeline.people_chip
VARIANTS = {"fitted": averaged(fitted),
            "fitted + first": averaged(lambda t, f: fitted(t, f, with_first=True)),
            "fitted + first, both mirrored": averaged(
                lambda t, f: fitted(t, f, True, budget_for_first=2)),
            "fitted + its neighbours + first, on the whole photo": with_globals(
                people_chip=lambda keypoints, shape: (0, 0, shape[1], shape[0])),
            "fitted + neighbours two rungs off + first, on the whole photo": with_globals(
                PHOTO_NEIGHBOURS=(2, -2, 1, -1, 3, -3),
                people_chip=lambda keypoints, shape: (0, 0, shape[1], shape[0])),
            "the whole photo's passes weighted by predicted accuracy": weighted,
            "fitted + its neighbours + first, on the chip around the people": DEFAULT,
            "the same, the chip grown by 0.15": with_globals(
                people_chip=lambda keypoints, shape: CHIP(keypoints, shape, margin=0.15)),
            "the same, the chip grown by 0.5": with_globals(
                people_chip=lambda keypoints, shape: CHIP(keypoints, shape, margin=0.5))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=2.0)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--json", type=str)
    args = parser.parse_args()

    from bench.labelled import StafDetector, load_labelled, results_of
    from staf_deploy.evaluation import coco
    from staf_deploy.pipeline import TrackOptions
    from staf_export.validation import load_coco_held_out

    sets = {"labelled": load_labelled(),
            "coco-held-out": load_coco_held_out(DATA / "train" / "coco")}
    rows = []
    for name in args.variants:
        Tracker._photo_fields = VARIANTS[name]
        detector = StafDetector(name, TrackOptions(provider="cpu", budget=args.budget,
                                                   detect_shots=False,
                                                   reidentify_by_appearance=False))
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
