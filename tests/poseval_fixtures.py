"""Generated PoseTrack 2018 fixtures, and the official evaluator (poseval) run on them.

Each case is a ground truth of a few sequences of walking people and predictions damaged in
one way (noise, misses, false positives, id switches, tied scores, empty frames, overlapping
people, unlabelled frames, absent joints, ignore regions, or all of these), from a seed. Both
are written as poseval reads them: one file per sequence, PoseTrack-style names, head boxes on
the ground truth, as many prediction frames as ground-truth frames, in the same order.

poseval is the unmodified copy in ../shared/reference/poseval (beside the repository); it is
imported from there, never copied.
"""

import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

from staf_deploy.posetrack import JOINTS, KEYPOINTS

REPO = Path(__file__).resolve().parents[1]
POSEVAL_ROOT = REPO.parent / "shared" / "reference" / "poseval"
CATEGORY = {"id": 1, "name": "person", "supercategory": "person", "keypoints": KEYPOINTS}
CASES = ("noise", "misses", "false_positives", "id_switches", "ties", "empty_frames", "overlap",
         "unlabelled", "skipped_frames", "absent_joints", "ignore_regions", "everything")
FRAMES = 8
SEQUENCES = 3
TOLERANCE = 0.05  # how far staf-eval's figures may be from poseval's

# A standing person, joint offsets in pixels from the hips' centre (y down), about 150 px tall.
_BODY = {
    "head_top": (0, -95), "nose": (0, -80), "head_bottom": (0, -65),
    "right_shoulder": (-18, -58), "left_shoulder": (18, -58),
    "right_elbow": (-24, -32), "left_elbow": (24, -32),
    "right_wrist": (-26, -8), "left_wrist": (26, -8),
    "right_hip": (-10, 0), "left_hip": (10, 0),
    "right_knee": (-11, 30), "left_knee": (11, 30),
    "right_ankle": (-12, 58), "left_ankle": (12, 58),
}


def make_case(case, seed):
    """({sequence name: ground-truth document}, {sequence name: prediction document})."""
    rng = np.random.default_rng([CASES.index(case), seed])
    damages = set(CASES[:-1]) if case == "everything" else {case}
    ground_truth, predictions = {}, {}
    for number in range(SEQUENCES):
        name = f"{100 + number:06d}_mpii_test"
        gt_frames, pred_frames = _sequence(rng, damages)
        ground_truth[name] = _document(name, number, gt_frames, with_head_boxes=True)
        predictions[name] = _document(name, number, pred_frames, with_head_boxes=False)
    return ground_truth, predictions


def _sequence(rng, damages):
    """Frames as [{"labelled", "ignore", "people": [{"track_id", "joints", "scores"}]}]."""
    people = int(rng.integers(2, 5))
    starts = rng.uniform([60, 150], [560, 300], size=(people, 2))
    velocities = rng.uniform(-6, 6, size=(people, 2))
    if "overlap" in damages:
        starts[1] = starts[0] + rng.uniform(-3, 3, 2)  # two people nearly on top of each other
        velocities[1] = velocities[0]
    scale = rng.uniform(0.8, 1.2, people)
    switch_frame = int(rng.integers(2, FRAMES - 1))
    numbers = np.arange(FRAMES)
    if "skipped_frames" in damages:  # frames 1 to 4 apart, as where a video's frames were dropped
        numbers = np.cumsum(rng.integers(1, 5, FRAMES)) - 1
    gt_frames, pred_frames = [], []
    for index, number in enumerate(numbers):
        labelled = not ("unlabelled" in damages and index % 2 == 1)
        ignore = []
        if "ignore_regions" in damages and index % 3 == 0:
            ignore = [[(0, 0), (160, 0), (160, 480), (0, 480)]]  # the left edge of the image
        gt_people, pred_people = [], []
        for person in range(people):
            centre = starts[person] + number * velocities[person]
            joints = {name: tuple(centre + scale[person] * np.array(offset))
                      for name, offset in _BODY.items()}
            if "absent_joints" in damages:
                del joints["head_top"]
            for name in list(joints):
                if rng.random() < 0.08:  # occluded in the ground truth
                    del joints[name]
            gt_people.append({"track_id": person, "joints": joints})
            pred_people.append(_prediction(rng, person, joints, damages, index >= switch_frame, people))
        if "false_positives" in damages and rng.random() < 0.5:
            centre = rng.uniform([40, 150], [600, 330])
            joints = {name: tuple(centre + np.array(offset)) for name, offset in _BODY.items()}
            pred_people.append(_prediction(rng, 50 + index, joints, damages, False, people))
        if ignore:  # someone in the ignore region, where nobody is labelled
            joints = {name: (80 + x, 300 + y) for name, (x, y) in _BODY.items()}
            pred_people.append(_prediction(rng, 60 + index, joints, damages, False, people))
        if "empty_frames" in damages and index in (2, 5):
            (gt_people if index == 2 else pred_people).clear()
        if not labelled:
            gt_people = []
        pred_people = [person for person in pred_people if person is not None]
        gt_frames.append({"number": int(number), "labelled": labelled, "ignore": ignore,
                          "people": gt_people})
        pred_frames.append({"number": int(number), "labelled": True, "ignore": [], "people": pred_people})
    return gt_frames, pred_frames


def _prediction(rng, track_id, joints, damages, switched, people):
    if "misses" in damages and rng.random() < 0.15:
        return None
    if "id_switches" in damages and switched and track_id < 2 <= people:
        track_id = 1 - track_id  # people 0 and 1 swap ids from the switch frame on
    noise = 6.0 if damages & {"noise", "ties"} else 3.0
    predicted, scores = {}, {}
    for name, (x, y) in joints.items():
        if "misses" in damages and rng.random() < 0.15:
            continue
        predicted[name] = (x + rng.normal(0, noise), y + rng.normal(0, noise))
        scores[name] = float(rng.choice([0.5, 0.7, 0.9])) if "ties" in damages else float(rng.uniform(0.2, 1))
    return {"track_id": track_id, "joints": predicted, "scores": scores}


def _document(name, number, frames, with_head_boxes):
    images, annotations = [], []
    for frame in frames:
        frame_id = 10**10 + (100 + number) * 10**4 + frame["number"]
        image = {"id": frame_id, "frame_id": frame_id, "vid_id": f"{100 + number:06d}",
                 "file_name": f"images/val/{name}/{frame['number']:06d}.jpg",
                 "is_labeled": frame["labelled"],
                 "nframes": len(frames)}
        if frame["ignore"]:
            image["ignore_regions_x"] = [[float(x) for x, _ in region] for region in frame["ignore"]]
            image["ignore_regions_y"] = [[float(y) for _, y in region] for region in frame["ignore"]]
        images.append(image)
        for body in frame["people"]:
            keypoints, scores = [0.0] * 51, [0.0] * 17
            for joint, (x, y) in body["joints"].items():
                slot = KEYPOINTS.index(joint)
                keypoints[3 * slot: 3 * slot + 3] = [round(x, 2), round(y, 2), 1]
                scores[slot] = round(body.get("scores", {}).get(joint, 1.0), 3)
            annotation = {"id": len(annotations), "image_id": frame_id, "category_id": 1,
                          "track_id": body["track_id"], "keypoints": keypoints}
            if with_head_boxes:
                annotation["bbox_head"] = _head_box(body["joints"])
            else:
                annotation["scores"] = scores
            annotations.append(annotation)
    return {"images": images, "annotations": annotations, "categories": [dict(CATEGORY)]}


def _head_box(joints):
    """A head box of an annotator: around where the head is, whatever joints are labelled."""
    points = np.array(list(joints.values()))
    centre_x = float(np.mean(points[:, 0]))
    top = float(np.min(points[:, 1]))
    height = max(float(np.ptp(points[:, 1])), 1.0) / 5
    return [round(centre_x - height * 0.4, 2), round(top, 2), round(height * 0.8, 2), round(height, 2)]


def as_posetrack17(document):
    """The same sequence as a PoseTrack 2017 annolist document (values wrapped in lists)."""
    annolist = []
    for image in document["images"]:
        rects = []
        for annotation in document["annotations"]:
            if annotation["image_id"] != image["id"]:
                continue
            points = []
            for slot, name in enumerate(KEYPOINTS):
                x, y, visible = annotation["keypoints"][3 * slot: 3 * slot + 3]
                if name in JOINTS and visible:
                    point = {"id": [JOINTS.index(name)], "x": [x], "y": [y]}
                    if "scores" in annotation:
                        point["score"] = [annotation["scores"][slot]]
                    points.append(point)
            rect = {"track_id": [annotation["track_id"]], "annopoints": [{"point": points}]}
            if "bbox_head" in annotation:
                x, y, width, height = annotation["bbox_head"]
                rect.update(x1=[x], y1=[y], x2=[x + width], y2=[y + height])
            rects.append(rect)
        entry = {"image": [{"name": image["file_name"]}], "annorect": rects,
                 "is_labeled": [int(image["is_labeled"])]}
        if "ignore_regions_x" in image:
            entry["ignore_regions"] = [
                {"point": [{"x": [x], "y": [y]} for x, y in zip(xs, ys)]}
                for xs, ys in zip(image["ignore_regions_x"], image["ignore_regions_y"])]
        annolist.append(entry)
    return {"annolist": annolist}


def write_case(folder, case, seed, layout=None):
    """Write the case's ground truth and predictions under folder/gt and folder/pred
    (PoseTrack 2018, or with layout=as_posetrack17 2017)."""
    ground_truth, predictions = make_case(case, seed)
    if layout:
        ground_truth = {name: layout(document) for name, document in ground_truth.items()}
        predictions = {name: layout(document) for name, document in predictions.items()}
    return write_documents(folder / "gt", ground_truth), write_documents(folder / "pred", predictions)


def write_documents(folder, documents):
    folder.mkdir(parents=True, exist_ok=True)
    for name, document in documents.items():
        (folder / f"{name}.json").write_text(json.dumps(document))
    return folder


def poseval_available():
    return (POSEVAL_ROOT / "poseval" / "evaluate.py").is_file()


def run_poseval(gt_folder, pred_folder, output_folder):
    """poseval's figures: {metric: 15 per-joint values then Total, groups: {metric: 7 + Total}}.

    Called as poseval's own main() calls it (both evaluations on the data loaded once).
    """
    if str(POSEVAL_ROOT) not in sys.path:
        sys.path.insert(0, str(POSEVAL_ROOT))
    from poseval import eval_helpers
    from poseval.evaluateAP import evaluateAP
    from poseval.evaluateTracking import evaluateTracking

    with contextlib.redirect_stdout(io.StringIO()):
        gt_frames, pred_frames = eval_helpers.load_data_dir(
            ["", f"{gt_folder}/", f"{pred_folder}/"])
        ap, _, _ = evaluateAP(gt_frames, pred_frames, str(output_folder), False, False)
        tracking = evaluateTracking(gt_frames, pred_frames, str(output_folder), False, False)
    figures = {"ap": ap[:, 0], "mota": tracking["mota"][0], "motp": tracking["motp"][0],
               "precision": tracking["pre"][0], "recall": tracking["rec"][0]}
    groups = {name: np.array(eval_helpers.getCum(values[:, None])) for name, values in figures.items()}
    return {"joints": figures, "groups": groups}


def staf_figures(report):
    """staf-eval's report in the layout of run_poseval's."""
    metrics = ("ap", "mota", "motp", "precision", "recall")
    joints = {name: np.array([report[name]["joints"][joint] for joint in JOINTS]
                             + [report[name]["groups"]["Total"]]) for name in metrics}
    groups = {name: np.array(list(report[name]["groups"].values())) for name in metrics}
    return {"joints": joints, "groups": groups}


def assert_same_figures(ours, reference, label):
    """staf_figures(report) against run_poseval's figures: NaN where poseval's are, and within
    TOLERANCE elsewhere."""
    for part in ("joints", "groups"):
        for metric, expected in reference[part].items():
            got = ours[part][metric]
            assert np.array_equal(np.isnan(got), np.isnan(expected)), (label, part, metric, got, expected)
            known = ~np.isnan(expected)
            assert np.abs(got[known] - expected[known]).max(initial=0) <= TOLERANCE, (
                label, part, metric, got, expected)
