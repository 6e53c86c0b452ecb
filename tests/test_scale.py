"""The adaptive input scale (staf_deploy.scale): sizes, the height ladder, its hysteresis and
budget, the discovery pass, the state and the tracklets carried across a change of height,
photos' passes and their averaged fields, and the card's `scale` entry."""

import json
import re

import cv2
import numpy as np
import pytest

from conftest import SAMPLE, SHARED_DATA
from staf_deploy.card import CardError, ModelCard, parse_card
from staf_deploy.pipeline import TrackOptions, Tracker, covered
from staf_deploy.step import Fields, average_fields
from staf_deploy.scale import HeightChooser, PassLog, ScaleCard, budget_height, cost, \
    fitting_height, person_sizes
from staf_deploy.step import NetworkStep, read_model_card
from staf_deploy.tracks import Detections, PoseTracker
from staf_models import DEFAULT_MODEL, MODELS_DIR

LADDER = (152, 192, 232, 296, 368, 464, 576, 720, 896)
CARD = ScaleCard(size_limbs=np.array([[0, 1], [1, 2], [2, 3]]),
                 limb_per_height=np.array([0.25, 0.5, 0.25]), heights=LADDER,
                 curve_sizes=np.array([32.0, 64, 128, 215, 362, 724]),
                 curve_accuracy=np.array([0.0, 0.3, 0.6, 0.72, 0.62, 0.3]))


def slow_sizes(keypoints, limbs, shares):
    sizes = []
    for pose in keypoints:
        estimates = [np.hypot(*(pose[a, :2] - pose[b, :2])) / share
                     for (a, b), share in zip(limbs, shares) if pose[a, 2] > 0 and pose[b, 2] > 0]
        sizes.append(float(np.median(estimates)) if estimates else 0.0)
    return np.array(sizes)


def test_a_size_is_the_median_over_the_found_limbs_of_length_over_share():
    rng = np.random.default_rng(0)
    keypoints = rng.uniform(0, 200, (40, 4, 3))
    keypoints[..., 2] = rng.random((40, 4)) > 0.3
    assert np.allclose(person_sizes(keypoints, CARD.size_limbs, CARD.limb_per_height),
                       slow_sizes(keypoints, CARD.size_limbs, CARD.limb_per_height))
    # A standing person 100 px tall: every limb at its share.
    upright = np.array([[[0, 0, 1], [0, 25, 1], [0, 75, 1], [0, 100, 1]]], float)
    assert person_sizes(upright, CARD.size_limbs, CARD.limb_per_height)[0] == pytest.approx(100)
    assert person_sizes(np.zeros((0, 4, 3)), CARD.size_limbs, CARD.limb_per_height).shape == (0,)


def slow_fitting_height(sizes, frame_height, heights):
    predicted = [np.mean([np.interp(np.log(size * h / frame_height), np.log(CARD.curve_sizes),
                                    CARD.curve_accuracy) for size in sizes]) for h in heights]
    return min(h for h, p in zip(heights, predicted) if p >= max(predicted) - 0.01)


def test_the_fitting_height_is_the_cheapest_of_the_best_predicted_by_the_curve():
    frame_height = 600
    # 100 px people in a 600 px frame: 215 network px at a height of 1290, off the ladder's top.
    assert fitting_height(np.array([100.0]), 1 / frame_height, CARD) == 896
    assert fitting_height(np.array([100.0]), 1 / frame_height, CARD, [296, 368, 464]) == 464
    # 400 px people: 215 px at a height of 322; 296 predicts 0.70, 368 within 0.01 of it.
    assert fitting_height(np.array([400.0, 390, 410, 0]), 1 / frame_height, CARD) == 296
    # A crowd of small people and one large person: the large one is not pushed off the curve.
    mixed = np.array([60.0] * 5 + [550.0])
    assert fitting_height(mixed, 1 / frame_height, CARD) == slow_fitting_height(
        mixed, frame_height, LADDER)
    assert fitting_height(np.array([0.0]), 1 / frame_height, CARD) is None


def test_the_height_moves_one_rung_after_patience_and_never_past_the_budget():
    chooser = HeightChooser(CARD, 368, 2.0, 8, patience=3)
    assert chooser.height == 368
    # 576 costs 2.45x the default's pixels; 520 is the budget's own height (1.997x).
    assert chooser.heights[-2:] == [464, 520]
    small = np.array([60.0, 70.0])  # want the ladder's top in a 600 px frame
    heights = []
    for _ in range(9):
        chooser.next_passes()
        chooser.update(small, 1 / 600)
        heights.append(chooser.height)
    assert heights == [368, 368, 464, 464, 464, 520, 520, 520, 520]
    for _ in range(20):  # large people: down a rung every third frame, to the ladder's foot
        chooser.update(np.array([1500.0]), 1 / 600)
    assert chooser.height == 152


def test_the_budgets_own_height_tops_the_ladder_where_no_rung_spends_it():
    assert budget_height(368, 2.0, 8) == 520 and cost(520, 368) <= 2.0 < cost(528, 368)
    for budget, top in ((1.0, 368), (2.0, 520), (2.45, 576), (3.0, 632)):
        heights = HeightChooser(CARD, 368, budget, 8).heights
        assert heights[-1] == top and heights[:-1] == [h for h in LADDER if h < top], budget
    # Off the ladder, discovery is two of its rungs above the one below: 720 from 520.
    chooser = HeightChooser(CARD, 368, 2.0, 8)
    chooser.height = 520
    assert chooser.discovery_height() == 720
    # What 520 leaves of 2.0, 0.003 a frame, pays for one every thousand frames or so.
    assert all(chooser.next_passes() == (520, None) for _ in range(100))


def test_a_flapping_request_does_not_move_the_height():
    chooser = HeightChooser(CARD, 368, 2.0, 8, patience=3)
    for n in range(30):
        chooser.update(np.array([60.0] if n % 2 else [1500.0]), 1 / 600)
    assert chooser.height == 368


def test_discovery_runs_two_rungs_finer_as_often_as_the_budget_pays():
    chooser = HeightChooser(CARD, 368, 2.0, 8)
    passes = [chooser.next_passes() for _ in range(100)]
    assert passes[0] == (368, 576)  # the first frame has one
    discovered = [d for _, d in passes if d is not None]
    assert set(discovered) == {576}
    # 1.0 of the 2.0 left each frame, a 576 pass costs 2.45: about 100 / 2.45 of them.
    spent = sum(cost(h, 368) for h, _ in passes) + len(discovered) * cost(576, 368)
    assert spent <= 2.0 * 100 + cost(576, 368)
    assert len(discovered) == pytest.approx(100 / cost(576, 368), abs=2)


def test_the_pass_log_says_which_heights_ran_and_what_they_cost():
    log = PassLog(368)
    log.frames = 2
    log.ran([464])
    log.ran([464])
    log.ran([736], "discovery")
    assert log.summary() == ("heights 464 x2, 736 discovery x1; "
                             "3.6x the default's network pixels a frame")


def test_a_pose_is_covered_when_most_of_its_keypoints_lie_in_another_box():
    others = np.array([[[10, 10, 1], [20, 40, 1]]], np.float32)
    inside = np.array([[11, 12, 1], [19, 30, 1]], np.float32)
    outside = np.array([[60, 60, 1], [70, 80, 1]], np.float32)
    half = np.array([[11, 12, 1], [70, 80, 1]], np.float32)
    assert covered(np.stack([inside, outside, half]), others).tolist() == [True, False, True]
    assert covered(outside[None], others[:0]).tolist() == [False]


def test_rescaled_tracklets_keep_their_source_positions():
    tracker = PoseTracker(2, [(0, 0), (1, 1)], 8)
    pose = np.array([[[10.0, 20.0, 1.0], [12.0, 30.0, 0.8]]], np.float32)
    tracker.update(Detections(pose, np.ones(1, np.float32)), None, 0.0)
    old_cell, new_cell = 8 / 0.5, 8 / 0.8  # source px per grid cell at two input heights
    before = (tracker.tracks.poses[..., :2] + 0.5) * old_cell - 0.5
    height = tracker.tracks.height.copy()
    tracker.rescale(old_cell / new_cell)
    after = (tracker.tracks.poses[..., :2] + 0.5) * new_cell - 0.5
    assert np.allclose(before, after)
    assert np.allclose(tracker.tracks.height, height * old_cell / new_cell)


def test_the_shipped_cards_carry_a_scale_that_parses():
    for path in sorted(MODELS_DIR.glob("*.onnx")):
        card = read_model_card(path)
        assert isinstance(card, ModelCard) and card.scale is not None, path
        low, high = card.raw["scale"]["person_height_band"]
        assert low < card.raw["scale"]["best_person_height"] < high
        assert card.scale.curve_sizes[np.argmax(card.scale.curve_accuracy)] > low
        assert card.default_height in card.scale.heights
        assert len(card.scale.size_limbs) == len(card.scale.limb_per_height)


@pytest.mark.parametrize("change, problem", [
    (lambda s: s.update(size_limbs=[["nose", "tail"]]), "pairs of the skeleton's keypoint"),
    (lambda s: s.update(limb_per_height=[0.1]), "a positive number per size limb"),
    (lambda s: s.update(heights=[100]), "multiples of the stride"),
    (lambda s: s.update(accuracy_by_size=[[64, 0.5], [32, 0.6]]), "[size, mean OKS] points"),
])
def test_a_bad_scale_entry_is_one_clear_error(change, problem):
    raw = read_model_card(DEFAULT_MODEL).raw
    card = json.loads(json.dumps(raw))
    change(card["scale"])
    with pytest.raises(CardError, match="bad model card: .scale.*" + re.escape(problem)):
        parse_card(json.dumps(card))


def first_frames(count):
    capture = cv2.VideoCapture(str(SAMPLE))
    frames = [capture.read()[1] for _ in range(count)]
    capture.release()
    return frames


@pytest.mark.parametrize("model", ["staf-I-B-coco18.onnx", "staf-II-B-coco18.onnx"])
def test_the_state_follows_a_change_of_height_and_a_fresh_pass_leaves_it(model):
    frames = first_frames(3)
    plain = NetworkStep(MODELS_DIR / model, provider="cpu")
    plain(frames[0])
    expected = plain(frames[1], 464)  # the state resized from the 368 grid to the 464 one
    assert expected.heatmaps.shape[1:] == (58, 78)
    with_fresh = NetworkStep(MODELS_DIR / model, provider="cpu")
    with_fresh(frames[0])
    with_fresh(frames[0], 576, fresh=True, flip=True)
    got = with_fresh(frames[1], 464)
    for name in ("heatmaps", "pafs", "tafs"):
        assert np.array_equal(getattr(got, name), getattr(expected, name))
    # A fresh pass is a first frame: the same fields as a new step's first frame.
    first = NetworkStep(MODELS_DIR / model, provider="cpu")(frames[1], 576)
    assert np.array_equal(with_fresh(frames[1], 576, fresh=True).heatmaps, first.heatmaps)


def tracks_over(frames, schedule):
    tracker = Tracker(TrackOptions(provider="cpu", reidentify_by_appearance=False,
                                   detect_shots=False))
    schedule = iter(schedule)
    tracker.chooser.next_passes = lambda: next(schedule)
    results = list(tracker.track(frames, fps=10))
    return tracker, [{p.id for p in r.people} for r in results]


def test_ids_hold_across_a_change_of_height():
    # Without the tracklets moved to the new grid, the walker seen before the change would
    # come back as three new ids after it.
    frames = first_frames(26)
    tracker, switched = tracks_over(frames, [(368, None)] * 18 + [(464, None)] * 8)
    assert tracker.passes.counts == {"368": 18, "464": 8}
    assert switched[17] and all(switched[17] <= ids for ids in switched[18:])
    _, low = tracks_over(frames, [(368, None)] * 26)
    _, high = tracks_over(frames, [(464, None)] * 26)
    assert len(set().union(*switched)) <= max(len(set().union(*low)), len(set().union(*high)))


def test_a_fixed_height_runs_at_that_height_alone():
    tracker = Tracker(TrackOptions(provider="cpu", height=296))
    assert tracker.chooser is None and tracker.scale is None
    list(tracker.track(first_frames(2)))
    assert tracker.network.heights() == [296]


def test_a_photo_runs_a_first_pass_then_a_height_for_its_people():
    large = cv2.imread(str(SHARED_DATA / "astronaut.png"))  # one person filling the picture
    small = first_frames(1)[0]  # the sample's walkers, 50-110 px in a 576 px frame
    for image, fits in ((large, lambda h: h < 368), (small, lambda h: h > 368)):
        tracker = Tracker(TrackOptions(provider="cpu", stills=True))
        assert tracker.track_frame(image).people
        names = list(tracker.passes.counts)
        assert names[0] == "192 first pass" and len(names) >= 2
        assert fits(int(names[1].split()[0])), names  # the main pass; its neighbours follow
        assert tracker.passes.pixels <= 2.0 + 1e-9


def test_a_photos_passes_spend_the_budget_a_rung_above_the_fitting_height():
    tracker = Tracker(TrackOptions(provider="cpu", stills=True, budget=2.0))
    first = tracker.first_pass(cv2.imread(str(SHARED_DATA / "astronaut.png")))
    heights = tracker.photo_heights(first, (512, 512, 3))
    fits = fitting_height(first.sizes, tracker._scale_per_height((512, 512, 3)), tracker.scale)
    assert heights[0] == LADDER[LADDER.index(fits) + 1] < 368
    assert len(set(heights)) == len(heights)
    assert cost(first.height, 368) + sum(cost(h, 368) for h in heights
                                         if h != first.height) <= 2.0
    ladder = list(LADDER)
    assert {abs(ladder.index(h) - ladder.index(heights[0])) for h in heights[1:]} <= {1, 2, 3}
    nobody = tracker.first_pass(np.zeros((480, 640, 3), np.uint8))
    assert nobody.sizes.shape == (0,)
    assert tracker.photo_heights(nobody, (480, 640, 3))[0] == 464  # the largest it can pay for
    # A budget that pays for the first pass alone: nothing more runs.
    assert Tracker(TrackOptions(provider="cpu", stills=True, budget=0.3)).photo_heights(
        first, (512, 512, 3)) == []


def test_averaged_fields_lie_on_the_first_runs_grid():
    step = NetworkStep(DEFAULT_MODEL, provider="cpu")
    frame = first_frames(1)[0]
    fine, coarse = step(frame, 464, fresh=True), step(frame, 192, fresh=True)
    mean = average_fields([fine, coarse])
    assert mean.heatmaps.shape[1:] == fine.valid and mean.grid_to_source == fine.grid_to_source
    assert np.allclose(average_fields([fine, fine]).pafs,
                       fine.pafs[:, :fine.valid[0], :fine.valid[1]])
    assert average_fields([fine]) is fine


def linear_fields(slope, grid_to_source, origin, rows, columns, padding=2):
    """Fields whose every channel is slope . (source x, source y, 1) at each cell's centre,
    with `padding` cells of nonsense past the valid part, as a network's padding has."""
    y, x = np.mgrid[:rows + padding, :columns + padding].astype(np.float64)
    source_x = (x + 0.5) * grid_to_source - 0.5 + origin[0]
    source_y = (y + 0.5) * grid_to_source - 0.5 + origin[1]
    channel = slope[0] * source_x + slope[1] * source_y + slope[2]
    channel[rows:], channel[:, columns:] = 1e6, 1e6
    field = np.repeat(channel[None].astype(np.float32), 3, axis=0)
    return Fields(field, field.copy(), field.copy(), grid_to_source=grid_to_source,
                  valid=(rows, columns), origin=origin)


def slow_mean_on_grid(runs, slopes, grid_to_source, size):
    """Each cell of the grid: the mean over the runs that cover its source point of each run's
    own linear function there (a run covers the source points between its first and last
    valid cells' centres)."""
    out = np.zeros(size)
    for i in range(size[0]):
        for j in range(size[1]):
            point = ((j + 0.5) * grid_to_source - 0.5, (i + 0.5) * grid_to_source - 0.5)
            values = []
            for run, slope in zip(runs, slopes):
                low = [0.5 * run.grid_to_source - 0.5 + o for o in run.origin]
                high = [(n - 0.5) * run.grid_to_source - 0.5 + o
                        for n, o in zip((run.valid[1], run.valid[0]), run.origin)]
                if all(lo <= p <= hi for p, lo, hi in zip(point, low, high)):
                    values.append(slope[0] * point[0] + slope[1] * point[1] + slope[2])
            out[i, j] = np.mean(values)
    return out


def test_runs_and_chips_are_averaged_where_they_lie_on_the_frames_grid():
    # Bilinear resampling of a linear function is exact, so the average is the slow one's.
    frame = linear_fields((0.5, -0.25, 3.0), 8.0, (0, 0), 12, 16)  # 128 x 96 at 8 px a cell
    finer = linear_fields((0.5, -0.25, 3.0), 3.0, (0, 0), 32, 43)
    chip = linear_fields((-1.0, 2.0, 0.0), 4.0, (40, 24), 8, 10)  # x 40-80, y 24-56
    grid = (8.0, (12, 16))
    mean = average_fields([chip, frame, finer], grid=grid)
    slow = slow_mean_on_grid([chip, frame, finer], [(-1.0, 2.0, 0.0), (0.5, -0.25, 3.0),
                                                    (0.5, -0.25, 3.0)], *grid)
    assert mean.heatmaps.shape[1:] == (12, 16) and mean.grid_to_source == 8.0
    assert mean.origin == (0, 0)
    # Cells next to a run's edge are part-covered by it; away from the edges, the exact mean.
    inside = np.zeros((12, 16), bool)
    inside[1:-1, 1:-1] = True
    inside[2:8, 4:11] = False
    inside[3:7, 5:10] = True
    assert np.allclose(mean.heatmaps[1][inside], slow[inside], atol=1e-3)
    assert np.allclose(mean.tafs[0][inside], slow[inside], atol=1e-3)
    # Outside the chip, the whole-frame runs alone: no nonsense from any padding.
    assert np.abs(mean.pafs).max() < 1e3
    assert np.allclose(mean.heatmaps[0][0, :], slow[0, :], atol=1e-3)


def test_a_chips_keypoints_map_to_the_frame_through_its_origin():
    chip = Fields(np.zeros((1, 4, 4)), np.zeros((2, 4, 4)), np.zeros((2, 4, 4)),
                  grid_to_source=8.0, valid=(4, 4), origin=(100, 50))
    keypoints = np.array([[[1.0, 2.0, 0.9], [0.0, 0.0, 0.0]]], np.float32)
    source = chip.to_source(keypoints, (480, 640, 3))
    assert np.allclose(source[0, 0], [100 + 1.5 * 8 - 0.5, 50 + 2.5 * 8 - 0.5, 0.9])
    assert np.allclose(source[0, 1], 0)


def test_a_mirrored_only_pass_is_the_mirror_images_half_of_a_flipped_one():
    step = NetworkStep(DEFAULT_MODEL, provider="cpu")
    frame = first_frames(1)[0]
    plain, mirrored = step(frame, 296, fresh=True), step(frame, 296, fresh=True,
                                                         mirrored_only=True)
    flipped = step(frame, 296, fresh=True, flip=True)
    assert not np.allclose(mirrored.heatmaps, plain.heatmaps, atol=1e-3)
    for name in ("heatmaps", "pafs", "tafs"):
        assert np.allclose(getattr(average_fields([plain, mirrored]), name),
                           getattr(flipped, name), atol=1e-6)


def test_without_flip_a_photos_first_later_pass_runs_on_the_mirror_image():
    frame = first_frames(1)[0]
    for flip in (False, True):
        tracker = Tracker(TrackOptions(provider="cpu", stills=True, flip=flip, budget=4.0))
        tracker.track_frame(frame)
        names = list(tracker.passes.counts)
        assert len(names) >= 3 and names[0] == "192 first pass", names
        assert names[1].endswith(" mirrored") != flip, names
        assert not any(name.endswith(" mirrored") for name in names[2:]), names


def test_a_photos_fields_are_averaged_on_the_main_passs_grid():
    small, large = first_frames(1)[0], cv2.imread(str(SHARED_DATA / "astronaut.png"))
    main_is_first = []
    for frame, grown in ((small, 1.0), (large, 1.0), (large, 1.6)):
        tracker = Tracker(TrackOptions(provider="cpu", stills=True, budget=2.0))
        first = tracker.first_pass(frame)
        # The astronaut 1.6 times as tall: so tall that the first pass's height is the main one.
        first = first._replace(sizes=first.sizes * grown)
        tracker.first_pass = lambda frame: first
        heights = tracker.photo_heights(first, frame.shape)
        main_is_first.append(heights[0] == first.height)
        fields = tracker._photo_fields(frame)
        main = tracker.network(frame, heights[0], fresh=True, flip=False)
        assert (fields.grid_to_source, tuple(fields.valid)) == \
            (main.grid_to_source, tuple(main.valid))
        assert fields.heatmaps.shape[1:] == fields.valid
    assert main_is_first == [False, False, True]


def test_the_budget_must_be_positive():
    for budget in (0, -1.0):
        with pytest.raises(ValueError, match="budget"):
            TrackOptions(budget=budget)
