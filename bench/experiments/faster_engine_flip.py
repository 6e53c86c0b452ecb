"""Can a faster engine pay for --flip? Model I-B on each engine, with and without flip: step
time, AP on human labels, tracking on cam02 and vtest (needs OpenVINO and pycocotools).

`--flip` gains about 5 AP on the human labels and costs a second network run. On a CPU with
AMX, OpenVINO's bf16 runs a step several times faster than the default engine, so a flipped
pair in bf16 costs less than one step of today's default. This measures whether that pair keeps
what flip gains:
- step ms: the configurations' NetworkStep calls taking turns of 10 frames at 368 x 496
  (frames of the sample clip), median, in the same run;
- human labels: pooled COCO OKS AP, AP50 and AR on shared/data/labelled (bench.labelled), each
  image a first frame;
- tracking: AP, MOTA and id switches on cam02.mp4 (frames 0-99) and vtest.avi (frames 0-299)
  against their pseudo-ground-truth (Model I-B on the CPU provider in fp32 at a larger height,
  bench/common.py), as in `python -m bench precision`.

    python -m bench.experiments.faster_engine_flip [--json F]

Found (docs/faster_engine_flip.json and .log, 2026-12-17, a 2-core Xeon with AMX): bf16 with
flip scores 35.5 on the human labels (the default: 32.4) at 76 ms a step (the default engine,
OpenVINO fp16: 83 ms; bf16 alone: 31 ms), and tracks better on cam02 (AP / MOTA 80.3 / 64.1
against 77.9 / 60.4); but on vtest's small walkers it tracks 4.0 AP and 3.4 MOTA below the
default, where fp32 with flip stays within 0.7. So it is not made a default.
"""

import argparse
import json
import statistics
from dataclasses import replace

from bench.common import CLIPS, MODELS, network_frames, step_times, track_and_score
from bench.labelled import (StafDetector, load_labelled, plain_options, results_of,
                            scores_by_set)
from staf_deploy.engines import installed, supported_precisions
from staf_deploy.pipeline import TrackOptions
from staf_deploy.step import NetworkStep

MODEL = str(MODELS[0])
# (provider, precision, flip)
CONFIGURATIONS = [("cpu", "fp32", False), ("openvino", "fp16", False),
                  ("openvino", "bf16", False), ("openvino", "bf16", True), ("cpu", "fp32", True)]
TRACKED = ("cam02.mp4", "vtest.avi")
STEPS, WARMUP, TURN = 60, 10, 10


def name_of(provider, precision, flip):
    return f"{provider} {precision}" + (" --flip" if flip else "")


def speeds():
    networks = [NetworkStep(MODEL, provider, precision, flip=flip)
                for provider, precision, flip in CONFIGURATIONS]
    times = step_times(networks, network_frames(368, 496, STEPS), WARMUP, TURN)
    return [statistics.median(spent) for spent in times]


def labelled_figures(labelled, provider, precision, flip):
    options = replace(plain_options(), model=MODEL, provider=provider, precision=precision,
                      flip=flip)
    results, _ = results_of(StafDetector(name_of(provider, precision, flip), options),
                            labelled.images)
    return scores_by_set(labelled, results)["pooled"]


def tracking_figures(provider, precision, flip):
    options = TrackOptions(model=MODEL, provider=provider, precision=precision, flip=flip)
    figures = {clip: track_and_score(options, CLIPS[clip])[1] for clip in TRACKED}
    return {clip: {"ap": round(float(f["ap"]), 1), "mota": round(float(f["mota"]), 1),
                   "id_switches": int(f["id_switches"])} for clip, f in figures.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also save the figures here")
    args = parser.parse_args()
    if not installed("openvino") or "bf16" not in supported_precisions("openvino"):
        raise SystemExit("this experiment needs OpenVINO (pip install onnxruntime-ep-openvino) "
                         "on a CPU with bf16 (AVX512-BF16 or AMX)")
    labelled = load_labelled()
    rows = [{"configuration": name_of(*configuration), "step_ms": round(ms, 1)}
            for configuration, ms in zip(CONFIGURATIONS, speeds())]
    print(f"{'configuration':<24}{'step ms':>8}{'AP':>7}{'AP50':>7}{'AR':>7}"
          + "".join(f"{clip + ' AP/MOTA/IDsw':>28}" for clip in TRACKED))
    for row, configuration in zip(rows, CONFIGURATIONS):
        pooled = labelled_figures(labelled, *configuration)
        row["labelled"] = {key: round(pooled[key], 1) for key in ("AP", "AP50", "AR")}
        row["tracking"] = tracking_figures(*configuration)
        print(f"{row['configuration']:<24}{row['step_ms']:>8.1f}"
              + "".join(f"{row['labelled'][key]:>7.1f}" for key in ("AP", "AP50", "AR"))
              + "".join(f"{t['ap']:>14.1f} /{t['mota']:>6.1f} /{t['id_switches']:>4}"
                        for t in row["tracking"].values()), flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"model": MODELS[0].name, "rows": rows}, out, indent=2)


if __name__ == "__main__":
    main()
