"""Every benchmark in one invocation, on this machine, written up in docs/BENCHMARKS.md.

Runs, one after the other: bench/step_latency.py (network step alone), bench/end_to_end.py
(staf-track's pipeline and its split), bench/decoder_scaling.py's measure over 1 to 40 people,
bench/framerate.py (accuracy against frame rate, STAF against two baselines) and
bench/memory.py (peak RSS of a 1,000-frame run), and bench/live.py (live mode over a served stream,
where ffmpeg is installed). Each prints its figures as it goes; at the end
docs/BENCHMARKS.md (tables), docs/*.png (plots) and docs/benchmarks.json (every figure) are
written. Every number in them comes from this run.

    python bench/run_all.py            # the full run: 29 min on 2 busy cores, less when idle
    python bench/run_all.py --quick    # a few frames of each, into /tmp/staf-benchmarks-quick
"""

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(REPO))
import end_to_end  # noqa: E402
import engines  # noqa: E402
import framerate  # noqa: E402
import live  # noqa: E402
import memory  # noqa: E402
from decoder_scaling import measure as measure_decoder  # noqa: E402
from staf_models import DEFAULT_MODEL  # noqa: E402

MODELS = [REPO / "models" / f"staf-{m}-B-coco18.onnx" for m in ("I", "II", "III")]
VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"
PEOPLE = (1, 2, 5, 10, 15, 20, 25, 30, 35, 40)
FULL = {"step_steps": 40, "step_warmup": 5, "e2e_frames": 150, "e2e_warmup": 5,
        "decoder_frames": 60, "decoder_warmup": 10, "memory_frames": 1000, "memory_every": 100,
        "engines_e2e_frames": None, "live_seconds": 30}
QUICK = {"step_steps": 5, "step_warmup": 2, "e2e_frames": 20, "e2e_warmup": 3,
         "decoder_frames": 10, "decoder_warmup": 3, "memory_frames": 300, "memory_every": 100,
         "engines_e2e_frames": 30, "live_seconds": 5}
PART_LABELS = {"decode": "video decode", "network": "network step",
               "decoder_tracker": "decoder + tracker", "other": "other"}


def machine():
    with open("/proc/cpuinfo") as cpuinfo:
        cpu = next((line.split(":", 1)[1].strip() for line in cpuinfo
                    if line.startswith("model name")), platform.processor())
    with open("/proc/meminfo") as meminfo:
        memory_kib = next(int(line.split()[1]) for line in meminfo if line.startswith("MemTotal"))
    import cv2
    import numba
    import onnxruntime

    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(memory_kib / 2**20, 1),
            "os": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "onnxruntime": onnxruntime.__version__,
            "opencv": cv2.__version__, "numba": numba.__version__}


def step_latency(models, settings):
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "step_latency.json"
        subprocess.run([sys.executable, str(BENCH / "step_latency.py"), *map(str, models),
                        "--steps", str(settings["step_steps"]),
                        "--warmup", str(settings["step_warmup"]), "--json", str(out)],
                       check=True)
        return json.loads(out.read_text())


def decoder_scaling(settings):
    rows = [measure_decoder(n, settings["decoder_frames"], settings["decoder_warmup"], "B")
            for n in PEOPLE]
    print(f"decoder + tracker on oracle fields (46 x 82 grid, topology B), "
          f"{settings['decoder_frames']} timed frames after {settings['decoder_warmup']}")
    print(f"{'people':>6}{'decoded':>9}{'tracked':>9}{'median ms':>11}{'p90 ms':>9}")
    for row in rows:
        print(f"{row['people']:>6}{row['decoded_people_mean']:>9.1f}"
              f"{row['tracked_people_mean']:>9.1f}{row['ms_median']:>11.2f}{row['ms_p90']:>9.2f}")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS,
                        help="models for step latency and end to end (default: the shipped three)")
    parser.add_argument("--framerate-models", nargs="+", type=Path,
                        default=[framerate.GT_MODEL, DEFAULT_MODEL],
                        help="models tested against frame rate (default: Model I, the default)")
    parser.add_argument("--gt-model", type=Path, default=framerate.GT_MODEL,
                        help="model whose tracks are the pseudo-ground-truth")
    parser.add_argument("--memory-model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--height", type=int, default=368, help="network input height")
    parser.add_argument("--quick", action="store_true", help="a smoke run: a few frames each")
    parser.add_argument("--out", type=Path, default=None,
                        help="where the report goes (default: docs/, or "
                             "/tmp/staf-benchmarks-quick with --quick)")
    parser.add_argument("--sections", nargs="+", metavar="NAME",
                        help="run only these sections and keep the others' figures from the "
                             "report's benchmarks.json (the report says which run gave which)")
    args = parser.parse_args()
    out = args.out or (Path("/tmp/staf-benchmarks-quick") if args.quick else REPO / "docs")
    out.mkdir(parents=True, exist_ok=True)
    settings = dict(QUICK if args.quick else FULL, quick=args.quick, height=args.height)

    figures = {"machine": machine(), "settings": settings, "sections": {}}
    if args.sections:
        figures = json.loads((out / "benchmarks.json").read_text())
        figures["machine"] = machine()
    print("machine: " + ", ".join(f"{key} {value}" for key, value in figures["machine"].items()))
    sections = [
        ("step_latency", lambda: step_latency(args.models, settings)),
        ("end_to_end", lambda: end_to_end.run(args.models, VIDEO, settings["e2e_frames"],
                                              settings["e2e_warmup"], args.height)),
        ("decoder_scaling", lambda: decoder_scaling(settings)),
        ("framerate", lambda: framerate.run(args.framerate_models, args.gt_model, args.height,
                                            framerate.clips_for(args.quick))),
        ("engines", lambda: engines.run(args.models, settings["step_steps"],
                                        settings["step_warmup"], settings["engines_e2e_frames"],
                                        record=not args.quick)),
        ("memory", lambda: memory.run(args.memory_model, VIDEO, settings["memory_frames"],
                                      settings["memory_every"])),
    ]
    if shutil.which("ffmpeg"):  # it serves the live stream
        sections.append(("live", lambda: live.run(settings["live_seconds"], [None])))
    started = time.perf_counter()
    for name, section in sections:
        if args.sections and name not in args.sections:
            continue
        print(f"\n== {name}", flush=True)
        load_before, start = os.getloadavg()[0], time.perf_counter()
        figures[name] = section()
        figures["sections"][name] = {"seconds": time.perf_counter() - start,
                                     "load_before": load_before,
                                     "load_after": os.getloadavg()[0],
                                     "date": time.strftime("%Y-%m-%d")}
    figures["total_seconds"] = time.perf_counter() - started

    write_report(figures, out)
    print(f"\nwrote {out / 'BENCHMARKS.md'}, its plots and benchmarks.json in "
          f"{figures['total_seconds'] / 60:.1f} minutes")


# ---------------------------------------------------------------------------------------------
# The report


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def plot_end_to_end(rows, path):
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 0.8 + 0.6 * len(rows)))
    left = np.zeros(len(rows))
    names = [row["model"].removesuffix(".onnx") for row in rows]
    for part, label in PART_LABELS.items():
        values = np.array([row[f"{part}_ms"] for row in rows])
        axes.barh(names, values, left=left, label=label)
        left += values
    for y, row in enumerate(rows):
        axes.text(left[y], y, f" {row['fps']:.1f} fps", va="center")
    axes.set_xlim(0, left.max() * 1.2)
    axes.invert_yaxis()
    axes.set_xlabel("ms per frame (mean)")
    axes.set_title(f"staf-track pipeline, {rows[0]['video']}, input "
                   f"{rows[0]['network_input'][0]} x {rows[0]['network_input'][1]}, CPU")
    axes.legend(loc="lower right", fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_decoder_scaling(rows, path):
    import matplotlib.pyplot as plt

    people = [row["people"] for row in rows]
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.plot(people, [row["ms_median"] for row in rows], "o-", label="median")
    axes.plot(people, [row["ms_p90"] for row in rows], "s--", label="90th percentile")
    axes.set_xlabel("people in the frame")
    axes.set_ylabel("decoder + tracker ms per frame")
    axes.set_ylim(bottom=0)
    axes.set_title("PoseTracker.step on oracle fields (46 x 82 grid)")
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_framerate(figures, path):
    import matplotlib.pyplot as plt

    rows = figures["rows"]
    clips = list(dict.fromkeys(row["clip"] for row in rows))
    models = list(dict.fromkeys(row["model"] for row in rows))
    styles = ["-", "--", ":", "-."]
    figure, axes = plt.subplots(2, len(clips), figsize=(5.5 * len(clips), 7), squeeze=False)
    for column, clip in enumerate(clips):
        for row_number, (metric, label) in enumerate((("mota", "MOTA (%)"),
                                                      ("id_switches", "id switches"))):
            axes_here = axes[row_number, column]
            for model, style in zip(models, styles):
                for colour, tracker in zip(("C0", "C1", "C2"), framerate.TRACKERS):
                    points = [r for r in rows if r["clip"] == clip and r["model"] == model
                              and r["tracker"] == tracker]
                    axes_here.plot([r["fps"] for r in points], [r[metric] for r in points],
                                   style, marker="o", color=colour,
                                   label=f"{tracker}, {model.removesuffix('.onnx')}")
            fps = sorted({r["fps"] for r in rows if r["clip"] == clip})
            axes_here.set_xscale("log", base=2)
            axes_here.set_xticks(fps, [f"{f:g}" for f in fps])
            axes_here.minorticks_off()
            axes_here.set_xlabel("frames per second")
            axes_here.set_ylabel(label)
            axes_here.set_title(clip)
            axes_here.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(framerate.TRACKERS),
                  fontsize="small")
    figure.suptitle("Tracking against frame rate (pseudo-ground-truth: "
                    f"{figures['ground_truth'][0]['model'].removesuffix('.onnx')} at full rate)")
    figure.tight_layout(rect=(0, 0.04 + 0.025 * len(models), 1, 1))
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_report(figures, out):
    plot_end_to_end(figures["end_to_end"], out / "end_to_end_split.png")
    plot_decoder_scaling(figures["decoder_scaling"], out / "decoder_scaling.png")
    plot_framerate(figures["framerate"], out / "mota_vs_framerate.png")
    (out / "benchmarks.json").write_text(json.dumps(figures, indent=2) + "\n")
    (out / "BENCHMARKS.md").write_text(markdown(figures))


def markdown(figures):
    settings, host = figures["settings"], figures["machine"]
    sections = figures["sections"]
    load = ", ".join(f"{name} {value['load_before']:.1f}" for name, value in sections.items())
    runs = ", ".join(f"{name} {value.get('date', 'earlier')} ({value['seconds'] / 60:.1f} min)"
                     for name, value in sections.items())
    parts = [
        "# Benchmarks",
        "",
        ("**Quick smoke run: too few frames for these figures to mean much.**\n"
         if settings["quick"] else "")
        + f"Generated by `python bench/run_all.py{' --quick' if settings['quick'] else ''}` "
        "(`--sections NAME...` reruns some sections and keeps the others); every number below "
        f"comes from the run of its section (all of them are in `benchmarks.json`): {runs}.",
        "",
        f"Machine: {host['cpu']}, {host['cores']} cores, {host['memory_gib']} GiB; {host['os']}; "
        f"Python {host['python']}, numpy {host['numpy']}, onnxruntime {host['onnxruntime']} "
        f"(CPU execution provider; OpenVINO through onnxruntime-ep-openvino where a section "
        f"says so), OpenCV {host['opencv']}, Numba {host['numba']}.",
        f"One-minute load average as each section started: {load}. A load above what the "
        "benchmark itself uses means other work shared the cores, and times are inflated.",
    ]
    parts += step_latency_section(figures["step_latency"])
    parts += end_to_end_section(figures["end_to_end"])
    parts += decoder_section(figures["decoder_scaling"], settings)
    parts += framerate_section(figures["framerate"])
    parts += engines_section(figures["engines"])
    parts += memory_section(figures["memory"])
    if "live" in figures:
        parts += live.section(figures["live"])
    parts += identities_section(REPO / "docs")
    return "\n".join(parts) + "\n"


def step_latency_section(rows):
    return [
        "", "## Network step latency", "",
        f"`bench/step_latency.py`: `session.run` alone at {rows[0]['input'][0]} x "
        f"{rows[0]['input'][1]}, recurrent state fed back, frames of the sample clip.",
        "",
        table(["model", "type", "parameters (M)", "GFLOPs", "median ms", "p90 ms"],
              [[r["model"], r["model_type"], f"{r['parameters'] / 1e6:.2f}", f"{r['gflops']:.2f}",
                f"{r['median_ms']:.1f}", f"{r['p90_ms']:.1f}"] for r in rows]),
    ]


def end_to_end_section(rows):
    first = rows[0]
    return [
        "", "## End to end", "",
        f"`bench/end_to_end.py`: staf-track's pipeline (frames from the video, "
        f"`Tracker.track_frame`, the JSON writer) on {first['video']}, single scale, input "
        f"{first['network_input'][0]} x {first['network_input'][1]}, {first['frames']} timed "
        f"frames after {first['warmup']}; mean ms per frame, each part timed in the same run "
        "(other: shot detection, mapping to source pixels, writing).",
        "",
        table(["model", "decode", "network", "decoder + tracker", "other", "total", "fps",
               "network p90", "people per frame"],
              [[r["model"], f"{r['decode_ms']:.1f}", f"{r['network_ms']:.1f}",
                f"{r['decoder_tracker_ms']:.1f}", f"{r['other_ms']:.1f}", f"{r['total_ms']:.1f}",
                f"{r['fps']:.1f}", f"{r['network_ms_p90']:.1f}", f"{r['people_mean']:.1f}"]
               for r in rows]),
        "",
        "Share of the network step: " + ", ".join(
            f"{r['model']} {100 * r['network_ms'] / r['total_ms']:.0f} %" for r in rows) + ".",
        "",
        "![end to end split](end_to_end_split.png)",
    ]


def decoder_section(rows, settings):
    first, last = rows[0], rows[-1]
    middle = next(r for r in rows if r["people"] >= last["people"] / 2)
    def per_person(a, b):
        return (b["ms_median"] - a["ms_median"]) / (b["people"] - a["people"])

    per_person_low, per_person_high = per_person(first, middle), per_person(middle, last)
    return [
        "", "## Decoder + tracker against the number of people", "",
        "`bench/decoder_scaling.py`'s `measure`: only `PoseTracker.step` is timed, on exact "
        "oracle fields (46 x 82 grid, COCO-18, TAF topology B) of small people spread over the "
        f"frame, {settings['decoder_frames']} timed frames after {settings['decoder_warmup']} "
        "per setting. The ground truth here is the synthetic poses themselves.",
        "",
        table(["people", "decoded", "tracked", "median ms", "p90 ms"],
              [[r["people"], f"{r['decoded_people_mean']:.1f}", f"{r['tracked_people_mean']:.1f}",
                f"{r['ms_median']:.2f}", f"{r['ms_p90']:.2f}"] for r in rows]),
        "",
        f"What the curve shows: from {first['people']} to {last['people']} people the median "
        f"goes from {first['ms_median']:.2f} to {last['ms_median']:.2f} ms "
        f"({last['ms_median'] / first['ms_median']:.1f}x). Each added person costs "
        f"{per_person_low:.3f} ms between {first['people']} and {middle['people']} people and "
        f"{per_person_high:.3f} ms between {middle['people']} and {last['people']}; a cost "
        "per person that rises with the count means a superlinear term. The paper's claim "
        "(runtime nearly independent of the number of people) holds here only as far as the "
        f"decoder stays small next to the network step (see End to end).",
        "",
        "![decoder scaling](decoder_scaling.png)",
    ]


def framerate_section(figures):
    rows = figures["rows"]
    gt_rows = [[g["clip"], f"{g['start']}-{g['start'] + g['frames'] - 1}", g["model"],
                g["height"], f"{g['people_per_frame']:.1f}", g["tracks"]]
               for g in figures["ground_truth"]]
    best = []
    for clip, model, step in dict.fromkeys((r["clip"], r["model"], r["step"]) for r in rows):
        group = [r for r in rows if (r["clip"], r["model"], r["step"]) == (clip, model, step)]
        top = max(group, key=lambda r: r["mota"])
        fewest = min(group, key=lambda r: r["id_switches"])
        best.append(f"{clip}, {model}, 1/{step} rate: best MOTA {top['tracker']} "
                    f"({top['mota']:.1f}), fewest id switches {fewest['tracker']} "
                    f"({fewest['id_switches']})")
    return [
        "", "## Tracking accuracy against frame rate", "",
        "`bench/framerate.py`: each tested model runs at height "
        f"{figures['height']} on every frame, every 2nd and every 4th frame of each clip (its "
        "TAFs then link frames that far apart). Three trackers give ids to the same per-frame "
        "decoded poses: (a) STAF, `PoseTracker` (TAF votes, then its distance fallback and "
        "occlusion memory); (b) greedy keypoint distance to the previous frame's poses; "
        "(c) the paper's Lucas-Kanade baseline: the previous frame's keypoints moved by "
        "pyramidal LK (21 x 21 window, 3 levels), then greedy keypoint distance. (b) and (c) "
        "match consecutive frames only (no occlusion memory), with a gate of half the "
        "previous pose's size (`bench/baselines.py`).",
        "",
        "**Ground truth used by every figure in this section: pseudo-ground-truth**, not human "
        "labels (none exist for these clips): the tracks of the model below, run by STAF at "
        "the full frame rate at a larger input height, written as PoseTrack 2018 JSON and "
        "scored with `staf_deploy.evaluation` (what `staf-eval` prints), which derives each "
        "person's head box from its keypoints. For a subsampled run it is restricted to the "
        "kept frames. Its ids come from STAF's own tracker, which favours (a); MOTA also "
        "counts every disagreement in the poses themselves, which all three trackers share "
        "(compare AP), so the differences between trackers come mostly from id switches (and from "
        "which small unmatched poses each one leaves unreported). vtest.avi's frames 0-299 "
        "are training footage of the shipped Models II and III (`staf-train`); cam02.mp4 is "
        "held out.",
        "",
        table(["clip", "frames", "pseudo-GT model", "height", "people per frame", "tracks"],
              gt_rows),
        "",
        table(["clip", "model", "fps", "frames", "tracker", "MOTA", "id switches", "tracks",
               "AP", "precision", "recall"],
              [[r["clip"], r["model"], f"{r['fps']:g}", r["frames"], r["tracker"],
                f"{r['mota']:.1f}", r["id_switches"], r["tracks"], f"{r['ap']:.1f}",
                f"{r['precision']:.1f}", f"{r['recall']:.1f}"] for r in rows]),
        "",
        "MOTA, AP, precision and recall are the PoseTrack totals (mean over 15 joints), in %; "
        "id switches are summed over the 15 joints; tracks is the number of distinct ids "
        "reported.",
        "",
        *[f"- {line}" for line in best],
        "",
        "![MOTA against frame rate](mota_vs_framerate.png)",
    ]


def engines_section(figures):
    sizes = figures["sizes"]
    rows = figures["rows"]

    def check(row):
        if row["tracking"] is None:
            return "not checked", ""
        tracking = " / ".join(f"{t['ap']:.1f}, {t['mota']:.1f}, {t['id_switches']}"
                              for t in row["tracking"].values())
        error = row["field_error"]
        fields = ", ".join(f"{error['mean_abs'][n]:.4f} / {error['max_abs'][n]:.2f}"
                           for n in ("heatmaps", "pafs", "tafs"))
        return ("passed " if row["accuracy_passed"] else "**failed** ") + tracking, fields

    default = figures["default"]
    return [
        "", "## Engines and precisions", "",
        "`bench/engines.py`: each model on each engine available here. Step ms: `session.run` "
        "alone, median, recurrent state fed back, the engines taking turns step by step in one "
        "process. End to end: `staf-track vtest.avi -o t.json --model M --provider P "
        "--precision Q` as a whole process, start-up included, all frames, default height "
        "(368 x 496 input): fps = frames / wall seconds, and its peak RSS (GNU time). Accuracy: "
        "`bench/precision_check.py`, recorded in each card; field error = mean / max abs "
        "against the CPU provider in fp32 over 120 frames of vtest, cam01 and cam02 (heatmaps, "
        "PAFs, TAFs); tracking = AP, MOTA, id switches against **pseudo-ground-truth** (fp32 "
        "Model I-B at a larger height; no human labels exist) on held-out cam02 / vtest; a "
        "row passes when AP and MOTA are within 1.0 of the same model in fp32 and it has at "
        "most 2 more id switches. `--precision auto` picks only rows that passed.",
        "",
        table(["model", "engine", *[f"step ms {s}" for s in sizes], "x CPU fp32",
               "e2e fps vtest", "peak RSS MB", "accuracy check: cam02 / vtest",
               "field error"],
              [[r["model"], f"{r['provider']} {r['precision']}",
                *[f"{r['step_ms_by_size'][s]:.1f}" for s in sizes],
                f"{r['speedup_vs_cpu_fp32']:.2f}", f"{r['end_to_end_vtest']['fps']:.1f}",
                str(r["end_to_end_vtest"]["peak_rss_mb"]), *check(r)] for r in rows]),
        "",
        f"The default, `staf-track vtest.avi -o t.json` (no options): "
        f"{default['summary'].split('; wrote')[0]}; {default['fps']:.1f} fps as a whole "
        f"process ({default['frames']} frames in {default['wall_s']:.1f} s), peak RSS "
        f"{default['peak_rss_mb']} MB.",
    ]


def memory_section(figures):
    samples = figures["samples"]
    return [
        "", "## Memory", "",
        f"`bench/memory.py`: a fresh process tracks {figures['frames']} frames of "
        f"{figures['video']} (looped) with {figures['model']} at the default height on "
        f"{figures['engine']}, writing JSON, and samples its resident set size every "
        f"{figures['every']} frames. Where it goes, stage by stage (RSS after each):",
        "",
        table(["stage", "RSS MB", "added MB"],
              [[stage, f"{mb:.0f}", f"{mb - previous:+.0f}"] for (stage, mb), (_, previous)
               in zip(figures["stages"], [("", 0.0)] + figures["stages"][:-1])]),
        "",
        table(["frames", *[str(n) for n, _ in samples]],
              [["RSS (MB)", *[f"{mb:.0f}" for _, mb in samples]]]),
        "",
        f"Peak RSS {figures['peak_mb']:.0f} MB. Growth over the samples from frame "
        f"{2 * figures['every']} on: {figures['slope_mb_per_100_frames']:+.2f} MB per 100 "
        f"frames (the JSON output itself, {figures['output_mb']:.1f} MB, streams to disk). "
        f"Shot changes detected: {figures['shot_changes']}.",
    ]


def identities_section(docs):
    """Shot changes and re-acquisition, from the figures their own scripts saved in docs/
    (bench/shot_detection.py, bench/shot_reset.py, bench/reacquisition.py: they take too long
    to rerun here)."""
    parts = []
    path = docs / "reacquisition.json"
    if path.is_file():
        rows = json.loads(path.read_text())
        parts += [
            "", "## Identities per clip, with and without re-acquisition", "",
            "`python bench/reacquisition.py --models models/staf-II-B-coco18.onnx "
            "models/staf-I-B-coco18.onnx --json docs/reacquisition.json`: the network runs once "
            "per clip and model at the default height; the decoder and tracker are replayed on "
            "its fields (stored as float16) with each variant. *re-acquisition* is the default "
            "tracker (a lost tracklet is kept 2 s and matched again by predicted position or by "
            "looks); *no re-acquisition* is the tracker as it was before it (kept 10 frames, "
            "matched again by position only). Tracks and median track length (frames an id is "
            "reported in) are over every frame listed. **Id switches and MOTA use "
            "pseudo-ground-truth** (Model I-B tracked by the default tracker at full rate and "
            "height 576 for vtest.avi, 736 for the others; bench/framerate.py's), over frames "
            "0-299 of vtest.avi and all 100 frames of cam01.mp4 and cam02.mp4; id switches are "
            "summed over the 15 PoseTrack joints. vtest.avi's frames 0-299 and cam01.mp4 are "
            "training footage of the shipped Models II and III; cam02.mp4 is held out.",
            "",
            table(["clip", "model", "tracker", "frames", "people per frame", "tracks",
                   "median track length", "id switches", "MOTA", "shot changes"],
                  [[r["clip"], r["model"], r["variant"], r["frames"],
                    f"{r['people_per_frame']:.2f}", r["tracks"], f"{r['median_track_length']:g}",
                    r.get("id_switches", "-"), f"{r['mota']:.1f}" if "mota" in r else "-",
                    r["shot_changes"]] for r in rows]),
        ]
    path = docs / "shot_detection.json"
    if path.is_file():
        figures = json.loads(path.read_text())
        rows = figures["rows"]
        scored = [r for r in rows if "not scored" not in r["case"]]

        def number(value, digits=3):
            return f"{value:.{digits}f}" if value is not None else "-"
        parts += [
            "", "## Shot changes", "",
            "`python bench/shot_detection.py --json docs/shot_detection.json`: "
            f"`ShotChangeDetector` (min_change {figures['min_change']}, adaptive_ratio "
            f"{figures['adaptive_ratio']}, window {figures['window']}) on the shared clips, on "
            "synthetic non-cuts made from them (gain steps and 5-frame ramps of -25 % to +25 %, "
            "a flare of radius 200 px moving or appearing at once, shake of up to 3 % of the "
            "width and 3 degrees a frame, a still covering 60 % of the width sliding in, fast "
            "pans over stills) and on synthetic cuts (clips one after another, a jump along a "
            f"pan). {sum(r['ok'] for r in scored)} of {len(scored)} scored cases right. "
            "*change* is the detector's light-invariant content change between two frames.",
            "",
            table(["case", "right", "largest change inside a shot", "smallest change at a cut",
                   "its ratio to the recent mean"],
                  [[r["case"], "yes" if r["ok"] else "no", number(r["max_change_inside"]),
                    number(r["min_change_at_cut"]), number(r["min_ratio_at_cut"], 1)]
                   for r in rows]),
        ]
    path = docs / "shot_reset.json"
    if path.is_file():
        rows = json.loads(path.read_text())
        parts += [
            "", "### Keeping the tracklets at a shot change, or dropping them", "",
            "`python bench/shot_reset.py --json docs/shot_reset.json` (default model): a reset "
            "forced in the middle of cam02.mp4 (a false cut: the ideal is no new id after it) "
            "and vtest.avi followed by cam02.mp4 (a true cut, nobody in common: the ideal is "
            "no id on both sides).",
            "",
            table(["case", "tracklets at the cut", "ids before", "ids after", "new ids after",
                   "ids on both sides"],
                  [[r["case"], r["tracklets at the cut"], r["ids_before"], r["ids_after"],
                    r["new_ids_after"], r["ids_on_both_sides"]] for r in rows]),
        ]
    return parts


if __name__ == "__main__":
    main()
