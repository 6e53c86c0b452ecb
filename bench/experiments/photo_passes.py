"""How a photo's passes are combined: pick the pass that fits the people, or average its fields
with the cheap first pass's (and mirror images'), each within the same budget of network pixels.

Every variant runs the same first pass at 192 (Tracker.first_pass) and chooses the fitting
height from the model card's accuracy-by-size curve among the heights its budget leaves; they
differ in what they average:
- "fitted": the fitting pass alone, mirrored too where the budget pays for both;
- "fitted + first": that, averaged with the first pass's fields (already paid for);
- "fitted + first, both mirrored": the first pass mirrored too (0.27x more), the fitting height
  from what is left, mirrored where that pays; all averaged;
- "fitted + its neighbours + first": the fitting pass, then the ladder's rungs next to it (one
  above, one below, two above, ...) while the budget pays, none mirrored; all averaged with
  the first pass (Tracker.photo_heights: the default);
- "fitted + neighbours two rungs off + first": the same, the rungs two off the fitting height
  bought first (a wider spread of scales, as --multi-scale's 2x apart);
- "the default's passes weighted by predicted accuracy": each pass's fields weighted by the
  mean OKS the card's curve predicts at its height for the people found.
Ground truth: human labels, pooled OKS AP on shared/data/labelled and on the held-out split of
train/coco (bench.labelled's detector, each image a photo).

    python -m bench.experiments.photo_passes [--budget 2] [--variants NAME ...] [--json F]

Found (docs/photo_passes*.log and .json, 2026-12-22, a 2-core AMD EPYC), AP on labelled/ /
held-out COCO at budget 2: fitted 33.7 / 43.0; fitted + first 33.9 / 45.8; both mirrored
34.0 / 44.7; its neighbours + first 34.2 / 46.3 (`python -m bench adaptive_scale`'s run; 34.8
/ 46.3 before a pass at the first pass's own height stopped being run twice); two rungs off
34.4 / 46.2; weighted by predicted accuracy 35.7 / 45.3. The neighbours are the default: best
on the held-out COCO split (161 people), within 0.2 of the other unweighted variants on
labelled/ (57 people); the weighting won on labelled/ and lost on COCO.
"""

import argparse
import json

from bench.common import DATA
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
    """The default's passes, each weighted by the mean OKS the card's curve predicts at its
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


VARIANTS = {"fitted": fitted,
            "fitted + first": lambda t, f: fitted(t, f, with_first=True),
            "fitted + first, both mirrored": lambda t, f: fitted(t, f, True, budget_for_first=2),
            "fitted + its neighbours + first": None,  # Tracker._photo_fields, the default
            "fitted + neighbours two rungs off + first": (2, -2, 1, -1, 3, -3),
            "the default's passes weighted by predicted accuracy": weighted}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=2.0)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--json", type=str)
    args = parser.parse_args()

    from bench.labelled import StafDetector, load_labelled, results_of
    from staf_deploy.evaluation import coco
    from staf_deploy import pipeline
    from staf_deploy.pipeline import TrackOptions, Tracker
    from staf_export.validation import load_coco_held_out

    sets = {"labelled": load_labelled(),
            "coco-held-out": load_coco_held_out(DATA / "train" / "coco")}
    rows = []
    default, default_neighbours = Tracker._photo_fields, pipeline.PHOTO_NEIGHBOURS
    for name in args.variants:
        variant = VARIANTS[name]
        pipeline.PHOTO_NEIGHBOURS = variant if isinstance(variant, tuple) else default_neighbours
        Tracker._photo_fields = default if variant is None or isinstance(variant, tuple) else \
            variant if variant is weighted else \
            lambda self, frame, variant=variant: average_fields(variant(self, frame))
        detector = StafDetector(name, TrackOptions(provider="cpu", budget=args.budget,
                                                   detect_shots=False,
                                                   reidentify_by_appearance=False))
        row = {"variant": name}
        for set_name, labelled in sets.items():
            results, seconds = results_of(detector, labelled.images)
            figures = coco.evaluate(labelled.images, labelled.annotations, results)
            row[set_name] = {k: figures[k] for k in ("AP", "AP50", "AR")}
        rows.append(row)
        print(f"{name:<32}" + "".join(f"{s}: AP {row[s]['AP']:5.1f} AR {row[s]['AR']:5.1f}  "
                                      for s in sets), flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"budget": args.budget, "rows": rows}, out, indent=2)


if __name__ == "__main__":
    main()
