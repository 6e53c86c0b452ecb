"""Model I on labelled stills: the labels, the augmented crops and their targets, the teacher,
the validation detector and the trainer (staf_export.image_labels, teacher, validation,
image_training; staf-train --coco)."""

import json

import cv2
import numpy as np
import pytest

from conftest import REPO, SHARED_DATA
from staf_deploy.coco import KEYPOINTS as COCO17
from staf_deploy.skeletons import SKELETONS
from staf_export.image_labels import (COCO18_FROM_17, Augmentation, LabelledImage,
                                      PseudoLabelRules, coco18_people, coco_split,
                                      human_labelled, teacher_people, training_sample)

COCO18 = SKELETONS["COCO-18"]["keypoints"]
TEACHERS = SHARED_DATA / "teachers"
TRAIN_COCO = SHARED_DATA / "train" / "coco"


def person17(x0=100.0, y0=60.0, size=200.0):
    """A standing person: COCO-17 [x, y, 1] in pixels, left side at larger x (facing us)."""
    points = {"nose": (0.5, 0.05), "left_eye": (0.53, 0.03), "right_eye": (0.47, 0.03),
              "left_ear": (0.57, 0.05), "right_ear": (0.43, 0.05),
              "left_shoulder": (0.65, 0.2), "right_shoulder": (0.35, 0.2),
              "left_elbow": (0.7, 0.4), "right_elbow": (0.3, 0.4),
              "left_wrist": (0.72, 0.55), "right_wrist": (0.28, 0.55),
              "left_hip": (0.6, 0.55), "right_hip": (0.4, 0.55),
              "left_knee": (0.6, 0.75), "right_knee": (0.4, 0.75),
              "left_ankle": (0.6, 0.95), "right_ankle": (0.4, 0.95)}
    return np.array([[x0 + size * points[n][0], y0 + size * points[n][1], 1] for n in COCO17],
                    np.float32)


def identity_crop(size=368):
    return np.array([[1.0, 0, 0], [0, 1.0, 0]]), size


def test_coco17_maps_to_coco18_with_the_neck_between_the_shoulders():
    person = person17()
    matrix, crop = identity_crop()
    people = coco18_people(person[None], matrix, False, crop)[0]
    grid = lambda xy: (np.asarray(xy) + 0.5) / 8 - 0.5
    for k, name in enumerate(COCO18):
        if name == "neck":
            shoulders = person[[COCO17.index("left_shoulder"), COCO17.index("right_shoulder")]]
            assert np.allclose(people[k, :2], grid(shoulders[:, :2].mean(axis=0)))
        else:
            assert np.allclose(people[k, :2], grid(person[COCO17.index(name), :2]))
    assert (people[:, 2] == 1).all()
    one_shoulder = person.copy()
    one_shoulder[COCO17.index("left_shoulder")] = 0
    people = coco18_people(one_shoulder[None], matrix, False, crop)[0]
    assert (people[COCO18.index("neck")] == 0).all()
    assert (people[COCO18.index("left_shoulder")] == 0).all()
    assert (COCO18_FROM_17 == -1).sum() == 1


def test_a_mirrored_crop_swaps_left_and_right():
    person = person17()
    crop = 368
    mirror = np.array([[-1.0, 0, crop - 1], [0, 1.0, 0]])
    plain = coco18_people(person[None], identity_crop()[0], False, crop)[0]
    mirrored = coco18_people(person[None], mirror, True, crop)[0]
    grid_width = crop // 8
    for k, name in enumerate(COCO18):
        other = COCO18.index(name.replace("left", "@").replace("right", "left")
                             .replace("@", "right"))
        # The mirror's left wrist is where the plain crop's right wrist is, mirrored.
        assert np.allclose(mirrored[k, 0], grid_width - 1 - plain[other, 0], atol=1e-4)
        assert np.allclose(mirrored[k, 1], plain[other, 1])
    # The person faces us: after mirroring, the left shoulder is still at larger x.
    assert mirrored[COCO18.index("left_shoulder"), 0] > mirrored[COCO18.index("right_shoulder"), 0]


def test_targets_peak_at_the_labels_and_masks_leave_people_out():
    image = np.full((480, 640, 3), 90, np.uint8)
    person = person17(100, 60, 200)
    labelled = LabelledImage(REPO, person[None], np.array([[300, 100, 340, 300]], np.float32),
                             np.array([[150.0, 300.0]], np.float32), "human")
    augmentation = Augmentation(scale_range=(1.0, 1.0), max_rotation=0, flip=0, colour=False,
                                centre_jitter=0, height=480)
    crop, targets, weights = training_sample(image, labelled, np.random.default_rng(0),
                                             augmentation)
    assert crop.shape == (368, 368, 3) and targets.shape == (38 + 19, 46, 46)
    # The crop is centred on the person's mean keypoint: pixel p -> p - centre + 184, and the
    # cell of crop pixel q is (q + 0.5) / 8 - 0.5.
    centre = person[:, :2].mean(axis=0)
    cell = lambda xy: (np.asarray(xy, np.float64) - centre + 184 + 0.5) / 8 - 0.5
    heatmaps = targets[38:]
    for name in ("nose", "left_wrist", "right_ankle"):
        row, column = np.unravel_index(heatmaps[COCO18.index(name)].argmax(), (46, 46))
        assert np.abs(np.array([column, row]) - cell(person[COCO17.index(name), :2])).max() <= 0.5
        assert heatmaps[COCO18.index(name)].max() > 0.6
    assert np.allclose(heatmaps[-1], 1 - heatmaps[:-1].max(axis=0))
    # A PAF along the right forearm (elbow -> wrist) points down.
    limb = SKELETONS["COCO-18"]["limbs"].index([3, 4])
    _, cy = SKELETONS["COCO-18"]["paf_channels"][limb]
    assert targets[cy].max() > 0.9
    # The masked box's cells and those around the masked point weigh 0, the person's 1.
    (x0, y0), (x1, y1) = cell([300, 100]), cell([340, 300])
    assert (weights[int(np.ceil(y0)):int(y1) + 1, int(np.ceil(x0)):int(x1) + 1] == 0).all()
    px, py = np.round(cell([150, 300])).astype(int)
    assert weights[py, px] == 0
    nx, ny = np.round(cell(person[COCO17.index("nose"), :2])).astype(int)
    assert weights[ny, nx] == 1
    assert 0 < (weights == 0).sum() < weights.size / 4


def teacher_image(boxes, keypoint_scores):
    people = []
    for box, score in zip(boxes, keypoint_scores):
        keypoints = np.zeros((17, 3))
        keypoints[:, 0], keypoints[:, 1] = box[0] + 10, box[1] + 10
        keypoints[:, 2] = score
        people.append(keypoints.tolist())
    return {"boxes": [list(b) for b in boxes], "keypoints": people,
            "scores": [b[4] for b in boxes]}


def test_the_teachers_people_become_labels_only_where_it_is_sure():
    rules = PseudoLabelRules()
    unsure_keypoints = np.full(17, 0.9)
    unsure_keypoints[:12] = 0.1  # five sure keypoints: too few
    labels = teacher_image([[0, 0, 50, 100, 0.9],      # sure: labelled
                            [200, 0, 250, 100, 0.9],   # the human-labelled person
                            [300, 0, 350, 100, 0.3],   # an unsure box: masked
                            [400, 0, 450, 100, 0.1],   # too unsure to be anyone
                            [500, 0, 550, 100, 0.9]],  # too few sure keypoints: masked
                           [np.full(17, 0.9), np.full(17, 0.9), np.full(17, 0.9),
                            np.full(17, 0.9), unsure_keypoints])
    labels["keypoints"][0][3][2] = 0.2  # one unsure keypoint of the sure person: masked
    people, boxes, points = teacher_people(labels, rules, known_boxes=[[205, 0, 250, 100]])
    assert len(people) == 1 and people[0][3].tolist() == [0, 0, 0]
    assert (people[0][np.arange(17) != 3, 2] == 1).all()
    assert len(boxes) == 2
    assert np.allclose((boxes[:, 0] + boxes[:, 2]) / 2, [325, 525])
    assert np.allclose(boxes[:, 2] - boxes[:, 0], 50 * rules.mask_growth)
    assert points.tolist() == [[10.0, 10.0]]


@pytest.mark.skipif(not (TRAIN_COCO / "person_keypoints.json").is_file(),
                    reason="no shared/data/train/coco")
def test_the_held_out_split_is_every_eighth_coco_image_and_never_trained_on():
    from staf_export.image_labels import read_coco
    from staf_export.validation import load_coco_held_out

    images, by_image = read_coco(TRAIN_COCO)
    training, held_out = coco_split(images)
    assert len(held_out) == -(-len(images) // 8) and len(training) + len(held_out) == len(images)
    assert not {i["id"] for i in training} & {i["id"] for i in held_out}
    validation = load_coco_held_out(TRAIN_COCO)
    assert {i["id"] for i in validation.images} == {i["id"] for i in held_out}
    assert {a["image_id"] for a in validation.annotations} <= {i["id"] for i in held_out}
    labels = {f"coco/{image['file_name']}": teacher_image([], []) for image in training}
    human = human_labelled(TRAIN_COCO, training, by_image, labels, PseudoLabelRules(), False)
    assert [h.path.name for h in human] == [i["file_name"].split("/")[-1] for i in training]
    assert sum(len(h.people) for h in human) == sum(len(by_image.get(i["id"], []))
                                                    for i in training)


@pytest.mark.skipif(not (TEACHERS / "movenet-thunder.onnx").is_file(), reason="no teachers")
def test_the_teacher_finds_the_person_in_a_photo():
    from staf_export.teacher import Teacher

    image = cv2.imread(str(SHARED_DATA / "person.jpg"))
    keypoints, scores, boxes = Teacher(TEACHERS).people(image)
    assert scores[0] > 0.3
    x0, y0, x1, y1, _ = boxes[0]
    sure = keypoints[0][keypoints[0][:, 2] > 0.3]
    assert len(sure) >= 10
    assert ((sure[:, 0] >= x0 - 20) & (sure[:, 0] <= x1 + 20)).all()
    assert ((sure[:, 1] >= y0 - 20) & (sure[:, 1] <= y1 + 20)).all()
    nose, ankle = keypoints[0][COCO17.index("nose")], keypoints[0][COCO17.index("left_ankle")]
    assert nose[1] < ankle[1]  # head above feet


@pytest.mark.slow
def test_the_torch_validation_detector_finds_what_staf_track_finds(model_one):
    from staf_deploy.coco import slots_of, to_coco17
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_export.validation import TorchStills

    image = cv2.imread(str(SHARED_DATA / "kite.jpg"))
    keypoints, scores = TorchStills(model_one).detect(image)
    tracker = Tracker(TrackOptions(provider="cpu", stills=True, height=368,  # TorchStills'
                                   model=str(REPO / "models" / "staf-I-B-coco18.onnx")))
    detections = tracker.track_frame(image).detections
    expected = to_coco17(detections.keypoints, slots_of(tracker.card.skeleton.keypoints))
    assert len(keypoints) == len(expected) >= 2
    assert np.allclose(scores, detections.scores, atol=1e-3)
    assert np.abs(keypoints - expected).max() < 0.5


@pytest.mark.slow
def test_training_keeps_the_weights_the_held_out_figures_liked_best(model_one):
    import copy

    import torch
    from staf_export.image_training import ImageTrainingConfig, Samples, train_on_images

    step = copy.deepcopy(model_one)
    before = {k: v.clone() for k, v in step.state_dict().items()}
    image = cv2.imread(str(SHARED_DATA / "person.jpg"))
    path = SHARED_DATA / "person.jpg"
    labelled = LabelledImage(path, person17(250, 80, 280)[None], np.zeros((0, 4), np.float32),
                             np.zeros((0, 2), np.float32), "human")
    assert image is not None
    config = ImageTrainingConfig(steps=4, batch=1, evaluations=2, backbone_after=0.5,
                                 learning_rate=1e-3, backbone_rate=1e-4, distillation=1.0,
                                 augmentation=Augmentation(crop=128, height=240))
    scores = iter([5.0, 7.0, 6.0])  # step 0, step 2, step 4: step 2 is best
    seen = []

    def evaluate(trained):
        seen.append({k: v.clone() for k, v in trained.state_dict().items()})
        return {"select": next(scores)}

    history, best = train_on_images(step, Samples([labelled], [], config), config, evaluate,
                                    log=lambda _: None)
    assert best == {"step": 2, "figures": {"select": 7.0}}
    assert len(history) == 4 and all(np.isfinite(h["loss"]) for h in history)
    assert history[-1]["guard"] > 0  # the distillation guard pulls once the weights moved
    for name, value in step.state_dict().items():
        assert torch.equal(value, seen[1][name])
    stage = "stages.5.paf.layers.4.pointwise.weight"
    assert not torch.equal(before[stage], seen[1][stage])
    backbone = "backbone.conv0.weight"
    assert torch.equal(before[backbone], seen[1][backbone])  # joined after step 2
    assert not torch.equal(seen[1][backbone], seen[2][backbone])


@pytest.mark.slow
def test_staf_train_coco_refuses_missing_teacher_labels_in_one_line(tmp_path, paf_weights):
    from click.testing import CliRunner
    from staf_cli.train import main as staf_train

    if not (TRAIN_COCO / "person_keypoints.json").is_file():
        pytest.skip("no shared/data/train/coco")
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"images": {}}))
    common = ["--model", "I-B", "--weights", str(paf_weights), "--data", str(SHARED_DATA),
              "--out-dir", str(tmp_path / "out")]
    result = CliRunner().invoke(staf_train, common + ["--coco", str(TRAIN_COCO),
                                                      "--teacher-labels", str(labels)])
    assert result.exit_code == 1
    assert "the teacher's labels lack 504 --coco images" in result.output
    result = CliRunner().invoke(staf_train, common + ["--l2-sp", "0.1"])
    assert result.exit_code == 1 and "--l2-sp: only with --coco" in result.output
    result = CliRunner().invoke(staf_train, ["--model", "II-B"] + common[2:] +
                                ["--coco", str(TRAIN_COCO)])
    assert result.exit_code == 1 and "--coco trains Model I" in result.output


@pytest.mark.slow
@pytest.mark.skipif(not (TRAIN_COCO / "person_keypoints.json").is_file(),
                    reason="no shared/data/train/coco")
def test_targets_can_be_drawn_at_the_pretrained_networks_own_scale(model_one):
    from staf_export.image_labels import read_coco
    from staf_export.image_training import ImageTrainingConfig, Samples, fitted_target_scales

    images, by_image = read_coco(TRAIN_COCO)
    training = coco_split(images)[0][:4]
    labels = {f"coco/{image['file_name']}": teacher_image([], []) for image in training}
    human = human_labelled(TRAIN_COCO, training, by_image, labels, PseudoLabelRules(), False)
    config = ImageTrainingConfig(batch=2, augmentation=Augmentation(crop=256, height=368))
    paf_scale, heatmap_scale = fitted_target_scales(model_one, Samples(human, [], config),
                                                    crops=4)
    # The pretrained network's fields peak well under OpenPose's targets, but point the same way.
    assert 0.1 < paf_scale < 0.9 and 0.1 < heatmap_scale < 0.9
    scaled = Augmentation(crop=256, height=368, paf_scale=0.5, heatmap_scale=0.25)
    image = cv2.imread(str(human[0].path))
    _, plain, _ = training_sample(image, human[0], np.random.default_rng(0), config.augmentation)
    _, halved, _ = training_sample(image, human[0], np.random.default_rng(0), scaled)
    assert np.allclose(halved[:38], 0.5 * plain[:38])
    assert np.allclose(halved[38:-1], 0.25 * plain[38:-1])
    assert np.allclose(halved[-1], 1 - halved[38:-1].max(axis=0))
