"""Video Mode training: labels move with the augmentation, identities match, the loss falls."""

import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")

from conftest import SHARED_DATA  # noqa: E402
from staf_export.export import build_step, export_step, model_card  # noqa: E402
from staf_export.training import (Labeller, TrainingConfig, clip_loss, match_people,  # noqa: E402
                                  move_poses, read_video, real_clip, synthetic_clip,
                                  similarity_path, train)


def test_move_poses_follows_the_affine_map_and_drops_what_leaves_the_grid():
    poses = np.array([[[2.0, 3.0, 0.9], [10.0, 4.0, 0.8], [0.0, 0.0, 0.0]]], np.float32)
    shift = np.array([[1.0, 0.0, 16.0], [0.0, 1.0, -8.0]])  # +2 cells in x, -1 in y
    moved = move_poses(poses, shift, grid=(8, 12))
    assert np.allclose(moved[0, 0], [4.0, 2.0, 0.9])
    assert np.allclose(moved[0, 1], [0.0, 0.0, 0.0])  # x = 12 is off a 12-wide grid
    assert np.allclose(moved[0, 2], 0)


def test_similarity_path_starts_at_the_identity_and_stays_in_range():
    config = TrainingConfig()
    rng = np.random.default_rng(3)
    for _ in range(20):
        path = similarity_path(rng, 4, (256, 320), config)
        assert np.allclose(path[0], [[1, 0, 0], [0, 1, 0]])
        scale = np.sqrt(abs(np.linalg.det(path[-1][:, :2])))
        assert config.scale_range[0] - 1e-9 <= scale <= config.scale_range[1] + 1e-9


def test_match_people_is_conservative():
    person = np.zeros((18, 3), np.float32)
    person[:6] = [[5, 5, 1], [5, 7, 1], [4, 7, 1], [6, 7, 1], [5, 10, 1], [5, 13, 1]]
    far = person.copy()
    far[:6, 0] += 20
    near_twin = person.copy()
    near_twin[:6, 0] += 1.2
    moved = person.copy()
    moved[:6, 0] += 0.5
    assert match_people(np.stack([person, far]), np.stack([far + [[0.3, 0, 0]], moved]), 1.5) \
        == {0: 1, 1: 0}
    # Two candidates about as close: no sure match.
    assert match_people(np.stack([person, near_twin]), moved[None], 1.5) == {}


@pytest.fixture(scope="module")
def small_clips(paf_weights):
    config = TrainingConfig(sequence_length=3)
    labeller = Labeller(build_step("I", "B", graph_path=paf_weights), config)
    frames = read_video(SHARED_DATA / "vtest.avi", 1.0)[400:403]
    crop = [f[120:376, 440:760] for f in frames]  # 256 x 320 with two walkers
    rng = np.random.default_rng(0)
    real = real_clip("vtest 400-402", crop, labeller, config)
    synthetic = synthetic_clip("vtest 400 moved", crop[0], labeller, config, rng)
    return config, real, synthetic


def test_labels_have_people_and_identities(small_clips):
    config, real, synthetic = small_clips
    assert real.tracks.shape[1] >= 2  # people followed over all three frames
    assert (real.tracks[..., 2] > 0).sum(axis=2).min() >= config.label_min_keypoints - 3
    step = build_step("I", "B")
    tafs = real.taf_targets(step.links, config.taf_width)
    assert tafs.shape == (3, 2 * len(step.links), 32, 40)
    assert np.abs(tafs).max() == pytest.approx(1, abs=1e-5)
    assert synthetic.tracks.shape[0] == 3 and synthetic.tracks.shape[1] >= 2


def test_a_few_training_steps_lower_the_loss_and_the_export_still_runs(small_clips, tmp_path,
                                                                       paf_weights):
    config, real, synthetic = small_clips
    step = build_step("II", "B", graph_path=paf_weights)
    before = sum(v.item() for v in clip_loss(step, real, config.taf_width).values())
    train_config = TrainingConfig(model_type="II", topology="B", steps=6, learning_rate=3e-4)
    train(step, [real], train_config, log=lambda message: None)
    with torch.no_grad():
        after = sum(v.item() for v in clip_loss(step, real, config.taf_width).values())
    assert after < before
    path = export_step(step, tmp_path / "trained.onnx", model_card(step))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {"image": np.zeros((1, 64, 80, 3), np.uint8)}
    for value in session.get_inputs()[1:]:
        feeds[value.name] = np.zeros([d if isinstance(d, int) else (8 if "height" in d else 10)
                                      for d in value.shape], np.float32)
    heatmaps = session.run(["heatmaps"], feeds)[0]
    assert heatmaps.shape == (1, 19, 8, 10) and np.isfinite(heatmaps).all()
