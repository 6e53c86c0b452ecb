"""Accuracy check of each model x engine x precision against the same model in fp32.

For every model and every engine (provider, precision) available here:
(a) field error: the engine's heatmaps, PAFs and TAFs against onnxruntime's CPU provider in fp32
    on the same frames, each run with its own recurrent state fed back (so drift through the
    state counts), over FIELD_FRAMES frames of each of three clips;
(b) tracking: AP, MOTA and id switches against pseudo-ground-truth (fp32 Model I-B on the CPU
    provider at a larger height, as bench/framerate.py; no human labels exist for these clips)
    on held-out cam02.mp4 and on vtest.avi, compared with the same model in fp32 on the CPU
    provider. It passes when AP and MOTA are within 1.0 point of fp32 on every clip and it has
    at most 2 more id switches.

    python bench/precision_check.py [MODEL.onnx ...] [--record] [--json F]

--record stores the rows in each model card under measured.engines; `--precision auto` only
picks rows that passed.
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from framerate import Clip, kept_frames, score  # noqa: E402
from staf_deploy.engines import PROVIDERS, installed, supported_precisions  # noqa: E402
from staf_deploy.pipeline import Tracker  # noqa: E402
from staf_deploy.step import FIELD_NAMES, NetworkStep  # noqa: E402
from staf_deploy.video import open_video  # noqa: E402

DATA = REPO.parent / "shared" / "data"
MODELS = [REPO / "models" / f"staf-{m}-B-coco18.onnx" for m in ("I", "II", "III")]
GT_MODEL = REPO / "models" / "staf-I-B-coco18.onnx"
FIELD_CLIPS = [DATA / "vtest.avi", DATA / "cam01.mp4", DATA / "cam02.mp4"]
FIELD_FRAMES = 40
TRACKING_CLIPS = [Clip(DATA / "cam02.mp4", 0, 100, 736), Clip(DATA / "vtest.avi", 0, 200, 576)]
TOLERANCE = {"ap": 1.0, "mota": 1.0, "id_switches": 2}
REFERENCE = ("cpu", "fp32")


def engines():
    return [(provider, precision) for provider in PROVIDERS[1:]
            if provider != "cuda" and installed(provider)
            for precision in supported_precisions(provider)]


def clip_fields(model, engine):
    """Each field clip's fields on this engine: [(heatmaps, pafs, tafs) per frame] per clip."""
    fields = []
    for clip in FIELD_CLIPS:
        step = NetworkStep(model, *engine)
        fields.append([tuple(getattr(step(frame), name) for name in FIELD_NAMES)
                       for _, _, frame in open_video(clip).frames(max_frames=FIELD_FRAMES)])
    return fields


def field_error(reference, tested):
    """Mean and max absolute error of each field against the reference fields."""
    errors = [np.abs(got - expected)
              for clip_expected, clip_got in zip(reference, tested)
              for frame_expected, frame_got in zip(clip_expected, clip_got)
              for expected, got in zip(frame_expected, frame_got)]
    by_field = {name: errors[i::len(FIELD_NAMES)] for i, name in enumerate(FIELD_NAMES)}
    return {"frames": len(errors) // len(FIELD_NAMES), "clips": [c.name for c in FIELD_CLIPS],
            "mean_abs": {n: round(float(np.mean([e.mean() for e in es])), 5)
                         for n, es in by_field.items()},
            "max_abs": {n: round(float(max(e.max() for e in es)), 4)
                        for n, es in by_field.items()}}


def tracking(model, engine, clip, gt_results, gt_card):
    tracker = Tracker(model, provider=engine[0], precision=engine[1])
    results = list(tracker.track(kept_frames(clip, 1)))
    with tempfile.TemporaryDirectory() as folder:
        figures = score(gt_results, results, open_video(clip.path).info(), gt_card, folder)
    return {key: figures[key] for key in ("ap", "mota", "id_switches", "tracks")}


def check(model, ground_truths):
    rows = []
    reference_fields = clip_fields(model, REFERENCE)
    for engine in engines():
        row = {"provider": engine[0], "precision": engine[1],
               "field_error": field_error(reference_fields, clip_fields(model, engine)),
               "tracking": {}}
        for clip in TRACKING_CLIPS:
            row["tracking"][clip.path.name] = tracking(model, engine, clip,
                                                       *ground_truths[clip.path.name])
        rows.append(row)
        print_row(Path(model).name, row, flush=True)
    reference = next(r for r in rows if (r["provider"], r["precision"]) == REFERENCE)
    for row in rows:
        row["passed"] = all(
            reference["tracking"][clip][key] - row["tracking"][clip][key] <= TOLERANCE[key]
            if key != "id_switches" else
            row["tracking"][clip][key] - reference["tracking"][clip][key] <= TOLERANCE[key]
            for clip in row["tracking"] for key in TOLERANCE)
    return rows


def print_row(model, row, flush=False):
    errors = row["field_error"]
    cells = [f"{model:<24}{row['provider']:<10}{row['precision']:<6}"]
    cells += [f"{errors['mean_abs'][n]:>8.4f}/{errors['max_abs'][n]:<6.3f}" for n in FIELD_NAMES]
    for clip, figures in row["tracking"].items():
        cells.append(f"  {clip} AP {figures['ap']:5.1f} MOTA {figures['mota']:5.1f} "
                     f"idsw {figures['id_switches']:3d}")
    print("".join(cells), flush=flush)


def record_engine_rows(path, rows, details=None):
    """Merge rows into the card's measured.engines, keyed by (provider, precision): what another
    benchmark recorded in a row (bench/engines.py's step times) is kept."""
    from step_latency import read_card, record

    engines = (read_card(path).get("measured") or {}).get("engines", {})
    merged = {(r["provider"], r["precision"]): r for r in engines.get("rows", [])}
    for row in rows:
        key = (row["provider"], row["precision"])
        merged[key] = {**merged.get(key, {}), **row}
    record(path, "engines", {**engines, **(details or {}), "rows": list(merged.values())})


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS)
    parser.add_argument("--record", action="store_true",
                        help="store the rows in each model's card (measured.engines)")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    print("field error (mean/max abs) against cpu fp32 for heatmaps, pafs, tafs; tracking "
          "against pseudo-GT (fp32 Model I-B, cpu, larger height)")
    ground_truths = {}
    for clip in TRACKING_CLIPS:
        tracker = Tracker(GT_MODEL, provider="cpu", precision="fp32", height=clip.gt_height)
        ground_truths[clip.path.name] = (list(tracker.track(kept_frames(clip, 1))), tracker.card)
    ground_truth = [{"clip": c.path.name, "frames": c.frames, "model": GT_MODEL.name,
                     "height": c.gt_height, "engine": "cpu fp32"} for c in TRACKING_CLIPS]
    figures = {}
    for model in args.models:
        rows = check(model, ground_truths)
        figures[Path(model).name] = rows
        for row in rows:
            print(f"{Path(model).name} {row['provider']} {row['precision']}: "
                  f"{'passed' if row['passed'] else 'FAILED'}")
        if args.record:
            record_engine_rows(Path(model), rows, {"ground_truth": ground_truth,
                                                   "tolerance": TOLERANCE,
                                                   "reference": "cpu fp32"})
    if args.json:
        args.json.write_text(json.dumps({"ground_truth": ground_truth, "models": figures},
                                        indent=2))


if __name__ == "__main__":
    main()
