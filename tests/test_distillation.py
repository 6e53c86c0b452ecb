"""Model I distilled toward its own test-time augmentation (staf_export.distillation)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from click.testing import CliRunner  # noqa: E402

from conftest import REPO, SHARED_DATA  # noqa: E402
from staf_cli.train import main as staf_train  # noqa: E402
from staf_export.distillation import (DistillationConfig, Labels, Teacher, distil,  # noqa: E402
                                      drawn_as_ground_truth, held_out_loss)
from staf_export.training import read_video  # noqa: E402

pytestmark = pytest.mark.slow
MODEL_ONE = REPO / "models" / "staf-I-B-coco18.onnx"  # the pretrained network's weights


def frames():
    return [frame[100:400, 400:800] for frame in read_video(SHARED_DATA / "vtest.avi", 1.0, 300, 2)]


def test_a_teacher_without_augmentation_gives_the_students_own_fields(model_one):
    teacher = Teacher(MODEL_ONE, model_one, DistillationConfig(flip=False, height=192))
    features, target = teacher(frames()[0])
    assert features.dtype == target.dtype == np.float16
    # 300 x 368 at height 192 is 192 x 236, padded to 192 x 240.
    assert features.shape[1:] == target.shape[1:] == (24, 30)
    with torch.no_grad():
        pafs, heatmaps = model_one.multi_stage(torch.from_numpy(features[None].astype(np.float32)))
    own = np.concatenate([pafs[0].numpy(), heatmaps[0].numpy()])
    assert np.abs(own - target).max() < 0.01  # float16 features and targets


def test_a_multi_scale_teacher_labels_on_the_students_grid(model_one):
    plain = Teacher(MODEL_ONE, model_one, DistillationConfig(flip=False, height=192))
    larger = Teacher(MODEL_ONE, model_one, DistillationConfig(flip=True, multi_scale=True,
                                                             height=192))
    (features, target), (same_features, averaged) = plain(frames()[0]), larger(frames()[0])
    assert np.array_equal(features, same_features)
    assert averaged.shape == target.shape
    assert 0 < np.abs(averaged - target).mean() < 0.05  # the same people, seen better


def test_decoded_poses_are_drawn_as_ground_truth_and_unsure_people_left_out(model_one):
    config = DistillationConfig(targets="poses", height=368)
    teacher = Teacher(MODEL_ONE, model_one, config)
    labels = Labels(*map(list, zip(*[teacher(frame) for frame in frames()])))
    drawn = drawn_as_ground_truth(labels, model_one, config)
    assert drawn.features is labels.features
    for target, redrawn, mask in zip(labels.targets, drawn.targets, drawn.masks):
        assert redrawn.shape == target.shape and mask.shape == target.shape[1:]
        heatmaps = redrawn[model_one.paf_channels:-1].astype(np.float32)
        assert heatmaps.max() > 0.95  # a drawn keypoint peaks at 1
        assert set(np.unique(mask)) <= {0.0, 1.0} and mask.mean() > 0.5
        # Where the teacher saw no one, the drawn fields are background (but for the Gaussians'
        # tails) and no limb.
        empty = target[model_one.paf_channels:-1].astype(np.float32).max(axis=0) < 0.01
        assert np.mean(redrawn[-1][empty] > 0.99) > 0.95
        assert np.mean(np.abs(redrawn[:model_one.paf_channels][:, empty]).max(axis=0) == 0) > 0.95


def test_a_few_steps_bring_model_one_toward_the_flip_teacher(paf_weights):
    from staf_export.export import build_step

    step = build_step("I", "B", graph_path=paf_weights)
    config = DistillationConfig(height=192, steps=6, batch=2)
    teacher = Teacher(MODEL_ONE, step, config)
    labels = Labels(*map(list, zip(*[teacher(frame) for frame in frames()])))
    before = held_out_loss(step, labels)
    stage_weights = [p.detach().clone() for p in step.stages.parameters()]
    backbone_weights = [p.detach().clone() for p in step.backbone.parameters()]
    history = distil(step, labels, config, log=lambda message: None)
    assert len(history) == 6 and held_out_loss(step, labels) < before
    assert all(torch.equal(a, b) for a, b in zip(backbone_weights, step.backbone.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(stage_weights, step.stages.parameters()))


def test_only_the_last_stages_train_when_told(paf_weights):
    from staf_export.export import build_step

    step = build_step("I", "B", graph_path=paf_weights)
    config = DistillationConfig(height=192, steps=2, batch=1, trained_stages=2)
    labels = Labels(*map(list, zip(Teacher(MODEL_ONE, step, config)(frames()[0]))))
    before = [[p.detach().clone() for p in stage.parameters()] for stage in step.stages]
    distil(step, labels, config, log=lambda message: None)
    changed = [not all(torch.equal(a, b) for a, b in zip(weights, stage.parameters()))
               for weights, stage in zip(before, step.stages)]
    assert changed == [False] * 4 + [True] * 2


@pytest.mark.parametrize("model, option, message", [
    ("I-B", ["--taf-steps", "5"], "Error: --taf-steps: not used in training Model I"),
    ("I-B", ["--no-teacher-flip"], "Error: Model I needs a teacher better than itself: keep "
                                   "--teacher-flip or add --teacher-multi-scale"),
    ("II-B", ["--teacher-multi-scale"], "Error: --teacher-flip, --teacher-multi-scale, "
                                        "--teacher-targets and --trained-stages are for Model I"),
    ("III-B", ["--trained-stages", "1"], "Error: --teacher-flip, --teacher-multi-scale, "
                                         "--teacher-targets and --trained-stages are for Model I"),
])
def test_options_of_the_other_trainer_are_one_line_errors(tmp_path, paf_weights, model, option,
                                                          message):
    result = CliRunner().invoke(staf_train, [
        "--model", model, "--weights", str(paf_weights), "--data", str(SHARED_DATA),
        "--out-dir", str(tmp_path / "out"), *option])
    assert result.exit_code == 1
    assert result.output.strip() == message
    assert not (tmp_path / "out").exists()
