"""The input height that follows the people (staf_deploy.scale) against fixed heights, in one run.

Photos (human labels): pooled OKS AP on shared/data/labelled and on the held-out split of
train/coco, each image a photo, for fixed heights, the adaptive default (--height auto at the
default budget), and --flip and --multi-scale --flip at the old default height; ms per image
(after an untimed first photo) and its ratio to the old default's over both sets.

Video: clips whose people range from small to large, tracked at the fixed old default height
(368) and with the adaptive default. Ground truth: none is human; the reference is training's
teacher cascade (staf_export.teacher: RTMDet-nano, then MoveNet Thunder, far stronger and
slower) run on every frame, its people linked into tracks by box overlap from frame to frame
(TEACHER_IOU); it is a reference to compare against, not a judge. Scored with
staf_deploy.evaluation's corrected rules: AP, MOTA, id switches; and people per frame, tracks,
the longest tracks, fps and network pixels per frame relative to the fixed default.

Speed (vtest.avi, VTEST_FRAMES frames after 5 untimed, whole process as bench peers measures
it): the old default, the adaptive default, --multi-scale --flip, and YOLO11n-pose at 640 and
960 where its export exists (bench/peers/README.md).

    python -m bench adaptive_scale [--max-frames N] [--no-peers]
"""

import json
import time
from dataclasses import replace

import cv2
import numpy as np

from .common import DATA, REPO, SAMPLE, VTEST, Clip, kept_frames, machine, machine_line, \
    score, table

TITLE = "Input height that follows the people"
PHOTO_HEIGHTS = (192, 296, 368, 464, 576)
CLIPS = [Clip(SAMPLE, 60, 0), Clip(VTEST, 100, 0, 200), Clip(DATA / "cam02.mp4", 60, 0),
         Clip(DATA / "footage" / "mmaction2__demo_armwrestling.mp4", 60, 0),
         Clip(DATA / "footage" / "mmaction2__test_video_structuralize_basketball.mp4", 60, 0),
         Clip(DATA / "footage" / "intel__one-by-one-person-detection_indoor.mp4", 60, 0, 300)]
TEACHER_CACHE = REPO / "build" / "teacher-tracks"
TEACHER_IOU = 0.3  # a teacher box overlapping one of the frame before this much is that person
TEACHER_KEYPOINT_SCORE = 0.3
TEACHER_BOX_SCORE = 0.4
VTEST_FRAMES = 150


def add_arguments(parser):
    parser.add_argument("--max-frames", type=int, default=None,
                        help="frames per clip at most (default: each clip's own, 60-100)")
    parser.add_argument("--no-peers", action="store_true", help="leave YOLO11n-pose out")
    parser.add_argument("--parts", nargs="+", default=["photos", "video", "speed"],
                        choices=["photos", "video", "speed"])


def unavailable():
    missing = [c.name for c in CLIPS if not c.path.is_file()]
    if not (DATA / "labelled").is_dir():
        missing.append("labelled/")
    return f"missing in {DATA}: {', '.join(missing)}" if missing else None


def plain(**changes):
    from staf_deploy.pipeline import TrackOptions
    return TrackOptions(provider="cpu", **changes)


def photo_configurations():
    rows = [(f"fixed {h}" + (" (old default)" if h == 368 else ""), plain(height=h))
            for h in PHOTO_HEIGHTS]
    rows.append(("auto (the default, budget 2)", plain()))
    rows.append(("auto, budget 3", plain(budget=3.0)))
    rows.append(("fixed 368 --flip", plain(height=368, flip=True)))
    rows.append(("fixed 368 --multi-scale --flip", plain(height=368, multi_scale=True, flip=True)))
    return rows


def photos():
    from staf_deploy.evaluation import coco
    from staf_export.validation import load_coco_held_out

    from .labelled import StafDetector, load_labelled, results_of

    sets = {"labelled": load_labelled(), "coco-held-out":
            load_coco_held_out(DATA / "train" / "coco")}
    rows = []
    for name, options in photo_configurations():
        detector = StafDetector(name, replace(options, detect_shots=False,
                                              reidentify_by_appearance=False))
        row = {"name": name}
        detector.detect(cv2.imread(str(sets["labelled"].images[0]["path"])))  # untimed warm-up
        for set_name, labelled in sets.items():
            results, seconds = results_of(detector, labelled.images)
            figures = coco.evaluate(labelled.images, labelled.annotations, results)
            row[set_name] = {"AP": figures["AP"], "AP50": figures["AP50"], "AR": figures["AR"],
                             "ms_per_image": 1000 * seconds}
        row["passes"] = dict(detector.tracker.passes.counts)
        row["network_pixels"] = detector.tracker.passes.mean_cost()
        rows.append(row)
        print(f"{name:<34}" + "".join(
            f"{s}: AP {row[s]['AP']:5.1f} AR {row[s]['AR']:5.1f} {row[s]['ms_per_image']:5.0f} ms  "
            for s in sets) + f"{row['network_pixels']:.2f}x px", flush=True)
    return {"sets": {name: {"images": len(s.images),
                            "people": sum(a["num_keypoints"] > 0 for a in s.annotations)}
                     for name, s in sets.items()}, "rows": rows}


def teacher_tracks(chosen):
    """The teacher's people on every frame of the clip, linked into tracks by box overlap:
    [FrameResult] with COCO-18 keypoints; computed once and kept in TEACHER_CACHE."""
    from staf_deploy.results import FrameResult, Person
    from staf_export.image_labels import COCO18_FROM_17, MAPPED, NECK, SHOULDERS

    from .peers import make_teacher

    cache = TEACHER_CACHE / f"{chosen.name}-{chosen.first}-{chosen.frames}.json"
    if cache.is_file():
        frames = json.loads(cache.read_text())
    else:
        teacher, frames = make_teacher(), []
        for index, time_, frame in kept_frames(chosen):
            keypoints, scores, boxes = teacher.people(frame)
            frames.append({"index": index, "time": time_, "keypoints": keypoints.tolist(),
                           "scores": scores.tolist(), "boxes": boxes.tolist()})
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps(frames))
    results, previous, next_id = [], [], 0
    for frame in frames:
        keypoints17 = np.asarray(frame["keypoints"], np.float32).reshape(-1, 17, 3)
        boxes = np.asarray(frame["boxes"], np.float32).reshape(-1, 5)
        kept = boxes[:, 4] >= TEACHER_BOX_SCORE
        keypoints17, boxes = keypoints17[kept], boxes[kept]
        keypoints17[keypoints17[..., 2] < TEACHER_KEYPOINT_SCORE] = 0
        people18 = np.zeros((len(keypoints17), len(COCO18_FROM_17), 3), np.float32)
        people18[:, MAPPED] = keypoints17[:, COCO18_FROM_17[MAPPED]]
        both = (keypoints17[:, SHOULDERS, 2] > 0).all(axis=1)
        people18[both, NECK] = keypoints17[both][:, SHOULDERS].mean(axis=1)
        ids = link_by_overlap(boxes[:, :4], previous)
        for n in np.flatnonzero(ids < 0):
            ids[n], next_id = next_id, next_id + 1
        previous = list(zip(ids, boxes[:, :4]))
        results.append(FrameResult(index=frame["index"], time=frame["time"], people=[
            Person(id=int(i), score=float(b[4]), keypoints=k)
            for i, b, k in zip(ids, boxes, people18) if (k[:, 2] > 0).sum() >= 6]))
    return results


def link_by_overlap(boxes, previous):
    """Each box's id from the frame before's (id, box) pairs, greedily by IoU of at least
    TEACHER_IOU; -1 where none."""
    from staf_export.image_labels import box_iou

    ids = np.full(len(boxes), -1, np.int64)
    if not previous or not len(boxes):
        return ids
    before = np.array([box for _, box in previous])
    overlap = np.stack([box_iou(box, before) for box in boxes])
    for flat in np.argsort(-overlap, axis=None):
        n, m = np.unravel_index(flat, overlap.shape)
        if overlap[n, m] < TEACHER_IOU:
            break
        if ids[n] < 0 and previous[m][0] not in ids:
            ids[n] = previous[m][0]
    return ids


def boxes_of(people):
    """(N, 4) keypoint boxes of FrameResult people."""
    from staf_deploy.tracks import keypoint_boxes

    return keypoint_boxes(np.array([p.keypoints for p in people], np.float32)) if people else \
        np.zeros((0, 4))


def reference_greys(reference, chosen, min_frames=10):
    """Per reference track of `min_frames` or more: how dark the person is (the mean grey level
    in their box, 0-255), to tell the dark-clothed."""
    grey = {index: cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            for index, _, frame in kept_frames(chosen)}
    levels = {}
    for frame in reference:
        image = grey[frame.index]
        for person, box in zip(frame.people, boxes_of(frame.people)):
            x0, x1 = np.clip(box[[0, 2]], 0, image.shape[1] - 1).astype(int)
            y0, y1 = np.clip(box[[1, 3]], 0, image.shape[0] - 1).astype(int)
            levels.setdefault(person.id, []).append(float(image[y0:y1 + 1, x0:x1 + 1].mean()))
    return {track: round(float(np.mean(values))) for track, values in sorted(levels.items())
            if len(values) >= min_frames}


def reference_coverage(reference, results, greys, iou=TEACHER_IOU):
    """Per reference track in `greys` (reference_greys): its frames, and the frames a tracked
    person's box overlaps its box by `iou` or more: who is missed."""
    from staf_export.image_labels import box_iou

    tracked = {r.index: boxes_of(r.people) for r in results}
    counts = {track: [0, 0] for track in greys}
    for frame in reference:
        for person, box in zip(frame.people, boxes_of(frame.people)):
            if person.id in counts:
                counts[person.id][0] += 1
                counts[person.id][1] += bool(len(tracked[frame.index]) and
                                             box_iou(box, tracked[frame.index]).max() >= iou)
    return [{"track": track, "frames": frames, "matched": matched, "grey": greys[track]}
            for track, (frames, matched) in counts.items()]


def track_clip(options, chosen):
    """(results, seconds, the Tracker) of one configuration on a clip."""
    from staf_deploy.pipeline import Tracker

    tracker = Tracker(options)
    start = time.perf_counter()
    results = list(tracker.track(kept_frames(chosen), fps=0.0))
    return results, time.perf_counter() - start, tracker


def video(max_frames):
    from staf_deploy.video import open_video

    configurations = [("fixed 368 (old default)", plain(height=368)),
                      ("auto (the default, budget 2)", plain()),
                      ("auto, budget 3", plain(budget=3.0))]
    rows = []
    for chosen in CLIPS:
        chosen = replace(chosen, frames=min(chosen.frames, max_frames or chosen.frames))
        reference = teacher_tracks(chosen)
        greys = reference_greys(reference, chosen)
        info = open_video(chosen.path).info()
        for name, options in configurations:
            results, seconds, tracker = track_clip(options, chosen)
            figures = score(reference, results, info, tracker.card)
            coverage = reference_coverage(reference, results, greys)
            lengths = sorted(np.bincount([p.id for r in results for p in r.people]), reverse=True)
            rows.append({"clip": chosen.name, "first": chosen.first, "frames": len(results),
                         "configuration": name, "ap": figures["ap"], "mota": figures["mota"],
                         "id_switches": figures["id_switches"],
                         "people_per_frame": float(np.mean([len(r.people) for r in results])),
                         "tracks": figures["tracks"],
                         "longest_tracks": [int(n) for n in lengths[:5] if n],
                         "fps": len(results) / seconds,
                         "network_pixels": tracker.passes.mean_cost(),
                         "passes": dict(tracker.passes.counts), "coverage": coverage})
            row = rows[-1]
            print(f"{chosen.name[:40]:<40} {name:<30} AP {row['ap']:5.1f} MOTA {row['mota']:6.1f} "
                  f"sw {row['id_switches']:3d} people {row['people_per_frame']:4.2f} tracks "
                  f"{row['tracks']:3d} {row['fps']:4.1f} fps {row['network_pixels']:.2f}x px; "
                  "reference people matched: " + ", ".join(
                      f"{c['matched']}/{c['frames']} (grey {c['grey']})" for c in coverage),
                  flush=True)
        rows.append({"clip": chosen.name, "configuration": "teacher (the reference)",
                     "people_per_frame": float(np.mean([len(r.people) for r in reference])),
                     "tracks": len({p.id for r in reference for p in r.people})})
    return {"rows": rows}


def speed(no_peers):
    from .peers import fps_on_video, load_peers

    rows = []
    for name, options in (("fixed 368 (old default)", plain(height=368)),
                          ("auto (the default, budget 2)", plain()),
                          ("auto, budget 3", plain(budget=3.0)),
                          ("fixed 368 --multi-scale --flip",
                           plain(height=368, multi_scale=True, flip=True))):
        rows.append(staf_fps(name, options))
        print(f"{name:<34}{rows[-1]['fps']:6.2f} fps {rows[-1]['people_per_frame']:5.2f} people",
              flush=True)
    if not no_peers:
        for detector in load_peers(["YOLO11n-pose 640", "YOLO11n-pose 960"]):
            rows.append(fps_on_video(detector, VTEST, VTEST_FRAMES))
            print(f"{rows[-1]['name']:<34}{rows[-1]['fps']:6.2f} fps "
                  f"{rows[-1]['people_per_frame']:5.2f} people", flush=True)
    return {"video": VTEST.name, "frames": VTEST_FRAMES, "rows": rows}


def staf_fps(name, options, warmup=5):
    """fps over VTEST_FRAMES frames of vtest after `warmup` untimed ones, whole pipeline."""
    from staf_deploy.pipeline import Tracker
    from staf_deploy.video import open_video

    tracker = Tracker(options)
    frames = open_video(VTEST).frames(max_frames=warmup + VTEST_FRAMES)
    people, start = [], None
    for position, result in enumerate(tracker.track(frames, fps=10.0)):
        if position == warmup - 1:
            start = time.perf_counter()
        elif position >= warmup:
            people.append(len(result.people))
    seconds = time.perf_counter() - start
    return {"name": name, "frames": len(people), "seconds": seconds, "fps": len(people) / seconds,
            "people_per_frame": float(np.mean(people)),
            "network_pixels": tracker.passes.mean_cost(), "passes": dict(tracker.passes.counts)}


def run(args):
    figures = {"machine": machine_line(machine())}
    print(figures["machine"])
    if "photos" in args.parts:
        figures["photos"] = photos()
    if "video" in args.parts:
        figures["video"] = video(args.max_frames)
    if "speed" in args.parts:
        figures["speed"] = speed(args.no_peers)
    return figures


def photo_time(row, sets):
    """Mean ms per photo over all the sets' photos."""
    return sum(row[name]["ms_per_image"] * s["images"] for name, s in sets.items()) / \
        sum(s["images"] for s in sets.values())


def old_default_row(rows):
    return next(row for row in rows if "old default" in row["name"])


def plot_photos(photos, path):
    """Each photo configuration's AP on each set against its time a photo."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, sets = photos["rows"], photos["sets"]
    old_time = photo_time(old_default_row(rows), sets)
    figure, axes = plt.subplots(figsize=(8, 5))
    for set_name, marker in zip(sets, "os"):
        axes.plot([photo_time(row, sets) / old_time for row in rows],
                  [row[set_name]["AP"] for row in rows], marker, label=set_name)
    for row in rows:
        axes.annotate(row["name"].replace(" (old default)", ""),
                      (photo_time(row, sets) / old_time,
                       max(row[set_name]["AP"] for set_name in sets)),
                      textcoords="offset points", xytext=(4, 4), fontsize=7)
    axes.axvline(2.0, color="grey", linestyle=":", label="2x the old default's time")
    axes.set(xscale="log", xlabel="time a photo against the old default (fixed 368)",
             ylabel="OKS AP (human labels)", title="Photos: accuracy against time")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def sample_rows(figures):
    return [row for row in figures["video"]["rows"]
            if row["clip"] == SAMPLE.name and "coverage" in row]


def section(figures, out):
    lines = [f"One run on {figures['machine']}.", ""]
    if "photos" in figures:
        sets = figures["photos"]["sets"]
        old_time = photo_time(old_default_row(figures["photos"]["rows"]), sets)
        lines += ["**Photos.** Ground truth: human labels, pooled OKS AP (pycocotools): "
                  + ", ".join(f"{name} ({s['images']} images, {s['people']} people)"
                              for name, s in sets.items())
                  + ". Network pixels: per image, relative to one pass at 368.", "",
                  table(["configuration", *[f"{s}: AP / AP50 / AR" for s in sets],
                         "ms per image (labelled)", "time a photo against the old default",
                         "network pixels"],
                        [[row["name"], *[f"{row[s]['AP']:.1f} / {row[s]['AP50']:.1f} / "
                                         f"{row[s]['AR']:.1f}" for s in sets],
                          f"{row['labelled']['ms_per_image']:.0f}",
                          f"{photo_time(row, sets) / old_time:.2f}x",
                          f"{row['network_pixels']:.2f}x"] for row in figures["photos"]["rows"]]),
                  "", "![photo AP against time](photo_ap_against_time.png)", ""]
        plot_photos(figures["photos"], out / "photo_ap_against_time.png")
    if "video" in figures:
        lines += ["**Video.** Reference: the teacher cascade on every frame, linked into tracks "
                  "by box overlap (not human labels; it favours no STAF height, and it misses or "
                  "fragments small people in the background, which then count against STAF). AP "
                  "and MOTA: PoseTrack totals, corrected rules; MOTA is the mean of the joints' "
                  "MOTAs, so a joint the reference shows in a frame or two swings it by hundreds "
                  "of points.", "",
                  table(["clip", "configuration", "AP", "MOTA", "id switches", "people / frame",
                         "tracks", "longest tracks", "fps", "network pixels"],
                        [[row["clip"], row["configuration"],
                          *([f"{row['ap']:.1f}", f"{row['mota']:.1f}", row["id_switches"]]
                            if "ap" in row else ["", "", ""]),
                          f"{row['people_per_frame']:.2f}", row["tracks"],
                          ", ".join(map(str, row.get("longest_tracks", []))),
                          f"{row['fps']:.1f}" if "fps" in row else "",
                          f"{row['network_pixels']:.2f}x" if "network_pixels" in row else ""]
                         for row in figures["video"]["rows"]]), "",
                  "Per reference person (tracks of 10 frames or more) on the README sample: the "
                  "frames where a tracked person's box overlaps theirs (IoU 0.3), of their "
                  "frames; grey: how dark they are (mean grey level in their box).", "",
                  table(["configuration", *[f"person {c['track']} (grey {c['grey']})"
                                            for c in sample_rows(figures)[0]["coverage"]]],
                        [[row["configuration"], *[f"{c['matched']} / {c['frames']}"
                                                  for c in row["coverage"]]]
                         for row in sample_rows(figures)]), ""]
    if "speed" in figures:
        speed_figures = figures["speed"]
        lines += [f"**Speed** on {speed_figures['video']}, {speed_figures['frames']} timed frames "
                  "after 5, whole pipeline (CPU provider); YOLO11n-pose with onnxruntime on 2 "
                  "threads, people scoring at least 0.25.", "",
                  table(["configuration", "fps", "people per frame", "network pixels"],
                        [[row["name"], f"{row['fps']:.2f}", f"{row['people_per_frame']:.2f}",
                          f"{row['network_pixels']:.2f}x" if "network_pixels" in row else ""]
                         for row in speed_figures["rows"]]), ""]
    return lines
