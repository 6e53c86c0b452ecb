"""Accuracy check of each model x engine x precision against the same model in fp32.

For every model and every engine (provider, precision) available here:
(a) field error: the engine's heatmaps, PAFs and TAFs against onnxruntime's CPU provider in fp32
    on the same frames, each run with its own recurrent state fed back (so drift through the
    state counts), over `--field-frames` frames of each of three clips;
(b) tracking: AP, MOTA and id switches against pseudo-ground-truth (bench/common.py: fp32
    Model I-B on the CPU provider at a larger height; no human labels exist for these clips)
    on held-out cam02.mp4 and on vtest.avi, compared with the same model in fp32 on the CPU
    provider. It passes when AP and MOTA are within 1.0 point of fp32 on every clip and it has
    at most 2 more id switches.

    python -m bench precision [--models M.onnx ...] [--max-frames N] [--record]

--record stores the rows in each model card under measured.engines; `--precision auto` only
picks rows that passed.
"""

from pathlib import Path

import numpy as np

from .common import GT_MODEL, MODELS, add_max_frames, add_models, add_record, clip, \
    ground_truth_row, kept_frames, pseudo_ground_truth, record_engine_rows, table, \
    track_and_score

TITLE = "Engine accuracy"
FIELD_CLIPS = ("vtest.avi", "cam01.mp4", "cam02.mp4")
TRACKING_CLIPS = {"cam02.mp4": 100, "vtest.avi": 200}  # frames
TOLERANCE = {"ap": 1.0, "mota": 1.0, "id_switches": 2}
REFERENCE = ("cpu", "fp32")


def add_arguments(parser):
    add_models(parser, MODELS)
    parser.add_argument("--field-frames", type=int, default=40,
                        help="frames of each clip whose fields are compared")
    add_max_frames(parser, None, "frames tracked per clip (default: cam02.mp4's 100, "
                                 "vtest.avi's first 200)")
    add_record(parser, "engines")


def engines():
    """Every (provider, precision) available here but CUDA."""
    from staf_deploy.engines import PROVIDERS, installed, supported_precisions

    return [(provider, precision) for provider in PROVIDERS[1:]
            if provider != "cuda" and installed(provider)
            for precision in supported_precisions(provider)]


def clip_fields(model, engine, frames):
    """Each field clip's fields on this engine: [(heatmaps, pafs, tafs) per frame] per clip."""
    from staf_deploy.card import FIELD_NAMES
    from staf_deploy.step import NetworkStep

    fields = []
    for name in FIELD_CLIPS:
        step = NetworkStep(model, *engine)
        fields.append([tuple(getattr(step(frame), field) for field in FIELD_NAMES)
                       for _, _, frame in kept_frames(clip(name, frames))])
    return fields


def field_error(reference, tested):
    """Mean and max absolute error of each field against the reference fields."""
    from staf_deploy.card import FIELD_NAMES

    errors = [np.abs(got - expected)
              for clip_expected, clip_got in zip(reference, tested)
              for frame_expected, frame_got in zip(clip_expected, clip_got)
              for expected, got in zip(frame_expected, frame_got)]
    by_field = {name: errors[i::len(FIELD_NAMES)] for i, name in enumerate(FIELD_NAMES)}
    return {"frames": len(errors) // len(FIELD_NAMES), "clips": list(FIELD_CLIPS),
            "mean_abs": {n: round(float(np.mean([e.mean() for e in es])), 5)
                         for n, es in by_field.items()},
            "max_abs": {n: round(float(max(e.max() for e in es)), 4)
                        for n, es in by_field.items()}}


def tracking(model, engine, chosen):
    from staf_deploy.pipeline import TrackOptions

    _, figures = track_and_score(TrackOptions(model=model, provider=engine[0],
                                              precision=engine[1]), chosen)
    return {key: figures[key] for key in ("ap", "mota", "id_switches", "tracks")}


def check(model, ground_truths, field_frames):
    """One row per engine: its field error, its tracking figures and whether it passed."""
    rows = []
    reference_fields = clip_fields(model, REFERENCE, field_frames)
    for engine in engines():
        row = {"provider": engine[0], "precision": engine[1],
               "field_error": field_error(reference_fields,
                                          clip_fields(model, engine, field_frames)),
               "tracking": {name: tracking(model, engine, chosen)
                            for name, (chosen, _, _) in ground_truths.items()}}
        rows.append(row)
        print_row(Path(model).name, row)
    reference = next(r for r in rows if (r["provider"], r["precision"]) == REFERENCE)
    for row in rows:
        row["passed"] = all(
            reference["tracking"][name][key] - row["tracking"][name][key] <= TOLERANCE[key]
            if key != "id_switches" else
            row["tracking"][name][key] - reference["tracking"][name][key] <= TOLERANCE[key]
            for name in row["tracking"] for key in TOLERANCE)
    return rows


def print_row(model, row):
    errors = row["field_error"]
    cells = [f"{model:<24}{row['provider']:<10}{row['precision']:<6}"]
    cells += [f"{errors['mean_abs'][n]:>8.4f}/{errors['max_abs'][n]:<6.3f}"
              for n in errors["mean_abs"]]
    for name, figures in row["tracking"].items():
        cells.append(f"  {name} AP {figures['ap']:5.1f} MOTA {figures['mota']:5.1f} "
                     f"idsw {figures['id_switches']:3d}")
    print("".join(cells), flush=True)


def run(args):
    print("field error (mean/max abs) against cpu fp32 for heatmaps, pafs, tafs; tracking "
          "against pseudo-GT (fp32 Model I-B, cpu, larger height)")
    ground_truths = {}
    for name, frames in TRACKING_CLIPS.items():
        chosen = clip(name, frames, args.max_frames)
        ground_truths[name] = (chosen, *pseudo_ground_truth(chosen))
    figures = {"ground_truth": [{**ground_truth_row(chosen, results), "engine": "cpu fp32"}
                                for chosen, results, _ in ground_truths.values()],
               "tolerance": TOLERANCE, "models": {}}
    for model in args.models:
        rows = check(model, ground_truths, min(args.field_frames,
                                               args.max_frames or args.field_frames))
        figures["models"][Path(model).name] = rows
        for row in rows:
            print(f"{Path(model).name} {row['provider']} {row['precision']}: "
                  f"{'passed' if row['passed'] else 'FAILED'}")
        if args.record:
            record_engine_rows(Path(model), rows, {"ground_truth": figures["ground_truth"],
                                                   "tolerance": TOLERANCE,
                                                   "reference": "cpu fp32"})
    return figures


def section(figures, out):
    rows = [[model, f"{r['provider']} {r['precision']}", "passed" if r["passed"] else "**failed**",
             *[f"{r['field_error']['mean_abs'][n]:.4f} / {r['field_error']['max_abs'][n]:.2f}"
               for n in ("heatmaps", "pafs", "tafs")],
             *[f"{t['ap']:.1f}, {t['mota']:.1f}, {t['id_switches']}"
               for t in r["tracking"].values()]]
            for model, model_rows in figures["models"].items() for r in model_rows]
    clips = list(next(iter(figures["models"].values()))[0]["tracking"])
    truth = ", ".join(f"{g['clip']} frames 0-{g['frames'] - 1} at height {g['height']}"
                      for g in figures["ground_truth"])
    return [
        "Each model on each engine against the same model on the CPU provider in fp32. Field "
        "error: mean / max absolute difference of the heatmaps, PAFs and TAFs, each engine on "
        f"its own recurrent state, over {', '.join(FIELD_CLIPS)}. Tracking: AP, MOTA, id "
        f"switches against **pseudo-ground-truth** ({Path(GT_MODEL).name} in fp32 on the CPU "
        f"provider, {truth}; no human labels exist). A row passes when AP and MOTA are within "
        f"{TOLERANCE['ap']:g} of fp32 on every clip and it has at most "
        f"{TOLERANCE['id_switches']} more id switches; `--precision auto` picks only rows that "
        "passed (`--record` stores them in the card).",
        "",
        table(["model", "engine", "check", "heatmaps", "PAFs", "TAFs",
               *[f"{name}: AP, MOTA, id switches" for name in clips]], rows),
    ]
