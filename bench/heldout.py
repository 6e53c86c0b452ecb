"""Tracking on eleven held-out scenes: the ten clips of shared/data/footage and cam02.mp4.

None of them is training footage of a shipped model (the shipped Models II and III trained on
staf_export.footage.TRAINING_VIDEOS; Model I-B is the pretrained network). Each model runs on
every frame and on every 2nd frame of each clip, over the frames staf_export.footage.MORE_SCENES
gives (100 at most; the intel clip from its frame 300, where people have come in; cam02 from
frame 0). Ground truth: pseudo-ground-truth, Model I-B tracked by STAF at height 736 on every
frame (bench/common.py), which favours Model I-B; no human labels exist for these clips. Per
clip: PoseTrack AP and MOTA (corrected rules) and id switches; over all clips: AP and MOTA
averaged by frames (a clip whose ground truth has no one, and so no AP, left out), id switches
summed; and a plot of each clip's AP.

    python -m bench heldout [--models M.onnx ...] [--max-frames N] [--record]
"""

import math
from dataclasses import replace
from pathlib import Path

from .common import DATA, MODELS, Clip, add_max_frames, add_models, add_record, record, table, \
    track_and_score

TITLE = "Tracking on eleven held-out scenes"
STEPS = (1, 2)
GT_HEIGHT = 736


def add_arguments(parser):
    add_models(parser, MODELS)
    add_max_frames(parser, None, "frames per clip at most (default: up to 100, as listed)")
    add_record(parser, "held_out_video")


def held_out_clips(max_frames=None):
    from staf_export.footage import MORE_SCENES

    clips = [Clip(DATA / "footage" / name, frames, GT_HEIGHT, first)
             for name, _, first, frames in MORE_SCENES] + [Clip(DATA / "cam02.mp4", 100, GT_HEIGHT)]
    return [replace(c, frames=min(c.frames, max_frames or c.frames)) for c in clips]


def unavailable():
    missing = [c.name for c in held_out_clips() if not c.path.is_file()]
    return f"missing clips in {DATA}: {', '.join(missing)}" if missing else None


def model_rows(model, clips, step):
    """One row per clip, then the row over all of them."""
    from staf_deploy.pipeline import TrackOptions

    rows = []
    for chosen in clips:
        results, figures = track_and_score(TrackOptions(model=model, provider="cpu"), chosen,
                                           step)
        rows.append({"clip": chosen.name, "model": Path(model).name, "step": step,
                     "frames": len(results), **{key: figures[key] for key in
                                                ("ap", "mota", "id_switches")}})
    rows.append({"clip": "all", "model": Path(model).name, "step": step,
                 "frames": sum(row["frames"] for row in rows),
                 **{key: mean_by_frames(rows, key) for key in ("ap", "mota")},
                 "id_switches": sum(r["id_switches"] for r in rows)})
    return rows


def mean_by_frames(rows, key):
    """rows' `key` averaged by their frames, leaving out a clip without a figure (NaN: no
    person in its ground truth)."""
    scored = [row for row in rows if not math.isnan(row[key])]
    frames = sum(row["frames"] for row in scored)
    return sum(row[key] * row["frames"] for row in scored) / frames if frames else math.nan


def run(args):
    clips = held_out_clips(args.max_frames)
    print(f"{len(clips)} held-out clips; pseudo-ground-truth Model I-B at height {GT_HEIGHT}")
    print(f"{'clip':<52}{'model':<24}{'step':>5}{'frames':>7}{'AP':>7}{'MOTA':>8}{'IDsw':>6}")
    rows = []
    for model in args.models:
        for step in STEPS:
            for row in model_rows(model, clips, step):
                rows.append(row)
                print(f"{row['clip']:<52}{row['model']:<24}{step:>5}{row['frames']:>7}"
                      f"{row['ap']:7.1f}{row['mota']:8.1f}{row['id_switches']:>6}", flush=True)
        if args.record:
            record(Path(model), "held_out_video", {
                "ground_truth": f"pseudo-ground-truth: {MODELS[0].name} at height {GT_HEIGHT}",
                "clips": [c.name for c in clips],
                "all": [{k: round(v, 1) if isinstance(v, float) else v for k, v in r.items()}
                        for r in rows if r["model"] == Path(model).name and r["clip"] == "all"]})
    return {"clips": [c.name for c in clips], "rows": rows}


def section(figures, out):
    rows = figures["rows"]
    plot(rows, out / "held_out_ap.png")
    first = rows[0]["model"]
    negative = [r["clip"] for r in rows
                if (r["model"], r["step"]) == (first, 1) and r["clip"] != "all" and r["mota"] < 0]
    return [
        f"{len(figures['clips'])} clips no shipped model trained on: the ten of "
        "`shared/data/footage` (up to 100 frames each, the intel clip's from its frame 300, "
        "where people have come in) and cam02.mp4. Each model runs "
        "at its card's height on every frame, and on every 2nd frame (its TAFs then link frames "
        "that far apart).",
        "",
        f"**Ground truth: pseudo-ground-truth**, Model I-B tracked by STAF at height {GT_HEIGHT} "
        "on every frame, scored with `staf_deploy.evaluation`'s corrected rules; it favours "
        "Model I-B. A clip where Model I-B at its own height disagrees with that run on many "
        "people gives every model a low or negative MOTA: compare the rows with each other. "
        f"{first}'s MOTA is negative on {', '.join(negative) or 'none of them'}.",
        "",
        table(["model", "every", "frames", "AP", "MOTA", "id switches"],
              [[r["model"], r["step"], r["frames"], f"{r['ap']:.1f}", f"{r['mota']:.1f}",
                r["id_switches"]] for r in rows if r["clip"] == "all"]),
        "",
        "AP and MOTA (PoseTrack totals, %) averaged over the clips by frames; id switches summed "
        "over the clips' 15 joints. Per clip:",
        "",
        table(["clip", "model", "every", "frames", "AP", "MOTA", "id switches"],
              [[r["clip"], r["model"], r["step"], r["frames"], f"{r['ap']:.1f}",
                f"{r['mota']:.1f}", r["id_switches"]] for r in rows if r["clip"] != "all"]),
        "",
        "![AP per held-out clip](held_out_ap.png)",
    ]


def plot(rows, path):
    """AP per clip and model on every frame, as grouped horizontal bars."""
    import matplotlib.pyplot as plt
    import numpy as np

    rows = [r for r in rows if r["step"] == 1]
    clips = list(dict.fromkeys(r["clip"] for r in rows))
    models = list(dict.fromkeys(r["model"] for r in rows))
    bar = 0.8 / len(models)  # the bars' thickness: a clip's models share 0.8 of its row
    figure, axes = plt.subplots(figsize=(8, 1 + 0.45 * len(clips) * len(models) / 2))
    for number, model in enumerate(models):
        ap = {r["clip"]: r["ap"] for r in rows if r["model"] == model}
        axes.barh(np.arange(len(clips)) + number * bar, [ap[c] for c in clips], bar,
                  label=model.removesuffix(".onnx"))
    axes.set_yticks(np.arange(len(clips)) + bar * (len(models) - 1) / 2,
                    [c.removesuffix(".mp4") for c in clips], fontsize="small")
    axes.invert_yaxis()
    axes.set_xlim(0, 100)
    axes.set_xlabel(f"AP (%) against pseudo-ground-truth (Model I-B at height {GT_HEIGHT})")
    axes.set_title("Held-out scenes, every frame")
    axes.grid(axis="x", alpha=0.3)
    axes.legend(loc="lower right", fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
