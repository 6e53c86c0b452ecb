"""Model II training: labels move with the augmentation and the crop, identities match, the
training forward pass is the exported step's, Image Mode runs on first frames, the loss falls."""

import copy
import json
import re
from dataclasses import replace

import numpy as np
import onnx
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")
import torch.nn.functional as F  # noqa: E402
from click.testing import CliRunner  # noqa: E402

from conftest import SHARED_DATA  # noqa: E402
from staf_cli.train import main as staf_train  # noqa: E402
from staf_export.export import build_step, export_step, model_card  # noqa: E402
from staf_export.training import (Labeller, StudentFrames, TrainingConfig,  # noqa: E402
                                  Window, corrupt_state, field_loss, held_out_losses,
                                  joint_losses, label_frames, load_footage,
                                  make_window, match_people, move_poses, moved_footage,
                                  read_video, save_footage, similarity_path, spatial_loss,
                                  taf_loss, train)

pytestmark = pytest.mark.slow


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
def small_footage(model_one):
    config = TrainingConfig(sequence_length=3, moved_frames=3, crop_cells=(24, 32))
    labeller = Labeller(model_one, config)
    frames = read_video(SHARED_DATA / "vtest.avi", 1.0, 400, 3)
    crop = [f[120:376, 440:760] for f in frames]  # 256 x 320 with two walkers
    real = label_frames("vtest 400-402", crop, labeller)
    moved = moved_footage("vtest 400 moved", crop[0], labeller, config, np.random.default_rng(0))
    return config, real, moved


def test_labels_have_people_and_identities(small_footage):
    config, real, moved = small_footage
    window = make_window(real, [0, 1, 2], (0, 0, 32, 40), config)
    assert window.tracks.shape[1] >= 2  # people followed over all three frames
    assert (window.tracks[..., 2] > 0).sum(axis=2).min() >= config.label_min_keypoints - 3
    step = build_step("I", "B")
    tafs = window.taf_targets(step.links, config.taf_width)
    assert tafs.shape == (3, 2 * len(step.links), 32, 40)
    assert tafs.abs().max().item() == pytest.approx(1, abs=1e-5)
    assert moved.tracks.shape[0] == 3 and moved.tracks.shape[1] >= 2


def test_held_out_losses_also_run_each_clip_whole(small_footage, paf_weights):
    """Beside windows of sequence_length frames in crops, every frame of each held-out clip on
    its whole grid, unrolled from its first frame."""
    config, real, _ = small_footage
    step = build_step("II", "B", graph_path=paf_weights)
    losses = held_out_losses(step, [real], replace(config, sequence_length=2))
    whole = make_window(real, [0, 1, 2], (0, 0, *real.features.shape[2:]), config)
    with torch.no_grad():
        fields = spatial_loss(step, whole, 1, 0, 8, np.random.default_rng(0)).item()
        tafs = taf_loss(step, whole, 1, config.taf_width, 8).item()
    assert losses["fields_whole_clips"] == round(fields, 6)
    assert losses["tafs_whole_clips"] == round(tafs, 6)
    assert losses["fields"] != losses["fields_whole_clips"]


def test_a_window_crop_moves_the_labels_with_it(small_footage):
    config, real, _ = small_footage
    whole = make_window(real, [0, 1], (0, 0, 32, 40), config)
    cropped = make_window(real, [0, 1], (4, 6, 24, 32), config)
    assert torch.equal(cropped.features, whole.features[:, :, 4:28, 6:38])
    inside = cropped.tracks[..., 2] > 0
    assert inside.any()
    shifted = whole.tracks[..., :2] - [6, 4]
    assert np.allclose(cropped.tracks[..., :2][inside], shifted[inside])
    assert (cropped.tracks[..., 0][inside] <= 31).all() and (cropped.tracks[..., 1][inside] <= 23).all()


def test_the_foreground_weight_weighs_each_cell_by_the_teachers_response():
    rng = np.random.default_rng(0)
    target_pafs = torch.zeros(1, 4, 3, 5)
    target_heatmaps = torch.zeros(1, 3, 3, 5)
    target_heatmaps[0, 2] = 1.0  # background: not a person
    target_heatmaps[0, 0, 1, 1] = 0.8
    target_pafs[0, 3, 2, 4] = -0.5
    window = Window(torch.zeros(1, 1, 3, 5), target_pafs, target_heatmaps, np.zeros((1, 0, 2, 3)),
                    torch.ones(1, 1, 3, 5))
    pafs = torch.from_numpy(rng.normal(size=(1, 4, 3, 5)).astype(np.float32))
    heatmaps = torch.from_numpy(rng.normal(size=(1, 3, 3, 5)).astype(np.float32))
    weight = np.ones((3, 5))
    weight[1, 1], weight[2, 4] = 1 + 4 * 0.8, 1 + 4 * 0.5
    expected = sum(((output - target).numpy() ** 2 * weight).mean()
                   for output, target in ((pafs, target_pafs), (heatmaps, target_heatmaps)))
    assert np.isclose(field_loss(pafs, heatmaps, window, 0, 4.0).item(), expected)
    plain = F.mse_loss(pafs, target_pafs) + F.mse_loss(heatmaps, target_heatmaps)
    assert np.isclose(field_loss(pafs, heatmaps, window, 0, 0.0).item(), plain.item())


def test_corrupting_the_state_erases_only_the_chosen_person():
    pafs, heatmaps = torch.ones(1, 38, 20, 30), torch.ones(1, 19, 20, 30)
    person = np.zeros((1, 18, 3), np.float32)
    person[0, :3] = [[5, 5, 1], [6, 9, 1], [7, 12, 1]]
    kinds = {}
    for seed in range(40):
        erased_pafs, erased_heatmaps, kind = corrupt_state(pafs, heatmaps, person,
                                                           np.random.default_rng(seed))
        kinds[kind] = (erased_pafs, erased_heatmaps)
    assert set(kinds) == {"zeroed", "blurred", "shifted", "erased"}
    assert kinds["zeroed"][0].abs().sum() == 0
    erased = kinds["erased"][1][0, 0]
    assert erased[3:15, 3:10].abs().sum() == 0  # the person's box grown by 2 cells
    assert (erased[16:, :] == 1).all() and (erased[:, 11:] == 1).all()


def test_the_training_forward_pass_is_the_exported_steps():
    """StudentFrames (cached depthwise filtering of the features) against StafStep itself."""
    torch.manual_seed(0)
    step = build_step("II", "B", image_mode_iterations=3)
    for parameter in step.parameters():
        torch.nn.init.normal_(parameter, std=0.05)
    features = [torch.rand(1, 864, 10, 12) for _ in range(2)]
    with torch.no_grad():
        first = step.step_from_features(features[0], *step.zero_state(10, 12))
        second = step.step_from_features(features[1], *first[3:])
        frame = StudentFrames(step, features[0])
        pafs, heatmaps = frame.first_frame_fields()
        for _ in range(2):
            pafs, heatmaps = frame.recurrent(pafs, heatmaps)
        start_pafs = pafs
        pafs, heatmaps = frame.recurrent(pafs, heatmaps)
        tafs = frame.tafs(frame.taf_memory(), start_pafs, pafs, torch.zeros_like(first[2]))
        for mine, theirs in zip((heatmaps, pafs, tafs), first[:3]):
            assert torch.allclose(mine, theirs, atol=1e-5)
        later = StudentFrames(step, features[1])
        next_pafs, next_heatmaps = later.recurrent(pafs, heatmaps)
        next_tafs = later.tafs(frame.taf_memory(), pafs, next_pafs, tafs)
        for mine, theirs in zip((next_heatmaps, next_pafs, next_tafs), second[:3]):
            assert torch.allclose(mine, theirs, atol=1e-5)


def test_the_model_three_training_forward_pass_is_the_exported_steps():
    torch.manual_seed(0)
    step = build_step("III", "B")
    for parameter in step.parameters():
        torch.nn.init.normal_(parameter, std=0.05)
    features = [torch.rand(1, 864, 10, 12) for _ in range(3)]
    with torch.no_grad():
        outputs, state = [], step.zero_state(10, 12)
        for frame_features in features:
            *fields, = step.step_from_features(frame_features, *state)
            outputs.append(fields[:3])
            state = fields[3:]
        frame = StudentFrames(step, features[0])
        pafs, heatmaps = frame.first_frame_fields()
        tafs, memories = torch.zeros_like(outputs[0][2]), frame.memories()
        for t, frame_features in enumerate(features):
            frame = StudentFrames(step, frame_features)
            pafs, heatmaps, tafs = frame.fields_and_tafs(memories, pafs, heatmaps, tafs)
            memories = frame.memories()
            for mine, theirs in zip((heatmaps, pafs, tafs), outputs[t]):
                assert torch.allclose(mine, theirs, atol=1e-5)


def test_model_three_trains_both_its_losses_down(small_footage, paf_weights):
    config, real, _ = small_footage
    window = make_window(real, [0, 1, 2], (0, 0, 32, 40), config)
    step = build_step("III", "B", graph_path=paf_weights)
    rng = np.random.default_rng(0)
    with torch.no_grad():
        before = [loss.item() for loss in joint_losses(step, window, config.taf_width, 0, 8, rng)]
    train_config = TrainingConfig(model_type="III", spatial_steps=8, taf_steps=4,
                                  sequence_length=3, learning_rate=1e-4, crop_cells=(32, 40))
    train(step, [real], train_config, log=lambda message: None)
    with torch.no_grad():
        after = [loss.item() for loss in joint_losses(step, window, config.taf_width, 0, 8, rng)]
    assert after[0] < before[0] and after[1] < before[1]
    # The previous TAFs, which the PAF branch starts blind to, now reach it.
    tafs_start = step.paf_channels + 2 * 864
    assert step.stages[1].paf.layers[0].pointwise.weight[:, tafs_start:].abs().sum() > 0


@pytest.mark.parametrize("model, config, options, message", [
    ("III-B", {"model_type": "III", "image_mode_iterations": 3}, ["--image-mode-share", "0.25"],
     "Model III has no Image Mode: its first frame runs stage 1 once"),
    ("II-B", {"first_frame_depth": 4}, ["--first-frame-depth", "4"],
     "the first frame's pretrained stages 1 to 4 must come before the recurrent stage 3")])
def test_an_impossible_training_config_is_a_one_line_error_before_any_work(tmp_path, paf_weights,
                                                                            model, config, options,
                                                                            message):
    with pytest.raises(ValueError, match=re.escape(message)):
        TrainingConfig(**config)
    result = CliRunner().invoke(staf_train, [
        "--model", model, "--weights", str(paf_weights), "--data", str(SHARED_DATA),
        "--out-dir", str(tmp_path / "out"), *options])
    assert result.exit_code == 1
    assert result.output.strip() == f"Error: {message}"
    assert not (tmp_path / "out").exists()


def test_image_mode_runs_the_recurrent_stage_k_times_on_first_frames_only(tmp_path,
                                                                          exported_step):
    frame = read_video(SHARED_DATA / "vtest.avi", 1.0, 400, 2)
    image = [torch.from_numpy(f[120:376, 440:760].copy())[None] for f in frame]
    one_iteration, one_iteration_path = exported_step("II")
    three_iterations = copy.deepcopy(one_iteration)
    three_iterations.image_mode_iterations = 3
    three_iterations_path = export_step(three_iterations, tmp_path / "k3.onnx",
                                        model_card(three_iterations), 256, 320)
    fields = {}
    for k, step, path in ((1, one_iteration, one_iteration_path),
                          (3, three_iterations, three_iterations_path)):
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        state = {i.name: np.zeros([d if isinstance(d, int) else {"height": 32}.get(
            d.split("_")[0], 40) for d in i.shape], np.float32) for i in session.get_inputs()[1:]}
        first = session.run(None, {"image": image[0].numpy(), **state})
        with torch.no_grad():
            expected = step(image[0], *step.zero_state(32, 40))
        assert np.allclose(first[0], expected[0].numpy(), atol=1e-4)
        fields[k] = first[0]
        card = json.loads({p.key: p.value for p in onnx.load(path).metadata_props}["staf_card"])
        assert card["image_mode_iterations"] == k
        # Later frames: only one recurrent iteration, outside the first-frame If.
        later = [n for n in onnx.load(path).graph.node if n.op_type == "Conv"]
        if k == 1:
            later_convs = len(later)
        else:
            assert len(later) == later_convs
    assert np.abs(fields[3] - fields[1]).max() > 1e-3


def test_labelled_footage_round_trips_through_the_cache(small_footage, tmp_path):
    config, real, moved = small_footage
    save_footage(tmp_path / "cache", config.labelling(), [real], [moved])
    labelling, footage, held_out = load_footage(tmp_path / "cache")
    assert labelling == config.labelling()
    assert np.array_equal(footage[0].features, real.features)
    assert np.array_equal(held_out[0].tracks, moved.tracks)
    assert all(np.array_equal(a, b) for a, b in zip(footage[0].sure, real.sure))


def test_a_cache_is_labelled_for_its_footage_and_teacher(monkeypatch):
    import staf_export.training as training
    labelling = TrainingConfig().labelling()
    assert TrainingConfig(teacher_scale=1.5).labelling() != labelling
    assert TrainingConfig(spatial_steps=5).labelling() == labelling  # training, not labels
    more = TrainingConfig(more_scenes=True)
    assert more.labelling() != labelling and len(more.videos()) == len(training.TRAINING_VIDEOS) + 10
    monkeypatch.setattr(training, "TRAINING_VIDEOS", training.TRAINING_VIDEOS[:-1])
    assert TrainingConfig().labelling() != labelling


def test_a_few_training_steps_lower_the_loss_and_the_export_still_runs(small_footage, tmp_path,
                                                                       paf_weights):
    config, real, moved = small_footage
    window = make_window(real, [0, 1, 2], (0, 0, 32, 40), config)
    step = build_step("II", "B", graph_path=paf_weights)
    rng = np.random.default_rng(0)
    with torch.no_grad():
        before = spatial_loss(step, window, 1, 0, 8, rng).item()
        taf_before = taf_loss(step, window, 1, config.taf_width, 8).item()
    train_config = TrainingConfig(spatial_steps=8, taf_steps=4, sequence_length=3,
                                  learning_rate=1e-4, image_mode_iterations=1,
                                  image_mode_share=0, recovery_probability=0,
                                  crop_cells=(32, 40))
    train(step, [real], train_config, log=lambda message: None)
    with torch.no_grad():
        after = spatial_loss(step, window, 1, 0, 8, rng).item()
        taf_after = taf_loss(step, window, 1, config.taf_width, 8).item()
    assert after < before and taf_after < taf_before
    path = export_step(step, tmp_path / "trained.onnx", model_card(step))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {"image": np.zeros((1, 64, 80, 3), np.uint8)}
    for value in session.get_inputs()[1:]:
        feeds[value.name] = np.zeros([d if isinstance(d, int) else (8 if "height" in d else 10)
                                      for d in value.shape], np.float32)
    heatmaps = session.run(["heatmaps"], feeds)[0]
    assert heatmaps.shape == (1, 19, 8, 10) and np.isfinite(heatmaps).all()


def test_a_larger_teacher_labels_on_the_students_grid(model_one):
    frame = read_video(SHARED_DATA / "vtest.avi", 1.0, 400, 1)[0][120:376, 440:760]
    labels = {scale: Labeller(model_one, TrainingConfig(teacher_scale=scale))(frame)
              for scale in (1.0, 2.0)}
    (features, pafs, heatmaps, poses), (big_features, big_pafs, big_heatmaps, big_poses) = \
        labels[1.0], labels[2.0]
    assert np.array_equal(big_features, features)  # the student's own input
    assert big_pafs.shape == pafs.shape and big_heatmaps.shape == heatmaps.shape
    assert np.abs(big_heatmaps[:-1] - heatmaps[:-1]).mean() < 0.05  # the same people
    for person in poses[(poses[..., 2] > 0.3).sum(axis=1) >= 8]:
        seen = person[:, 2] > 0.3
        nearest = min(big_poses, key=lambda other: np.abs(other[seen, :2] - person[seen, :2]).sum())
        both = seen & (nearest[:, 2] > 0)
        assert np.median(np.linalg.norm(nearest[both, :2] - person[both, :2], axis=1)) < 1.0
