"""The Numba kernels against slow, obvious NumPy references on random inputs."""

import numpy as np
import pytest
from numba import njit

from staf_export.field_rendering import render_heatmaps
from staf_deploy.kernels import (
    compile_seconds, find_peaks, line_integral, number_of_samples, score_segments)


def reference_peaks(heatmaps, threshold):
    peaks = []
    for c, heatmap in enumerate(heatmaps.astype(np.float64)):
        height, width = heatmap.shape
        padded = np.pad(heatmap, 1, constant_values=-np.inf)
        for i in range(height):
            for j in range(width):
                value = heatmap[i, j]
                window = padded[i:i + 3, j:j + 3]
                earlier = window.ravel()[:4]
                later = window.ravel()[5:]
                if value <= threshold or (earlier > value).any() or (later >= value).any():
                    continue
                offsets = []
                for left, right, inside in ((padded[i + 1, j], padded[i + 1, j + 2], 0 < j < width - 1),
                                            (padded[i, j + 1], padded[i + 2, j + 1], 0 < i < height - 1)):
                    offset = 0.0
                    if inside and left > 0 and right > 0:
                        curvature = np.log(left) - 2 * np.log(value) + np.log(right)
                        if curvature < 0:
                            offset = np.clip(0.5 * (np.log(left) - np.log(right)) / curvature, -0.5, 0.5)
                    offsets.append(offset)
                peaks.append([j + offsets[0], i + offsets[1], value, c])
    return np.array(peaks, dtype=np.float64).reshape(-1, 4)


def reference_line_integral(field_x, field_y, p, q, stride, threshold):
    height, width = field_x.shape
    d = np.subtract(q, p, dtype=np.float64)
    length = np.hypot(*d)
    if length < 1e-6:
        return 0.0, 0.0
    samples = int(np.clip(np.floor(np.sqrt(5 * np.abs(d).max() * stride) + 0.5), 5, 25))
    points = np.asarray(p, np.float64) + np.linspace(0, 1, samples)[:, None] * d
    cols = np.clip(np.floor(points[:, 0] + 0.5).astype(int), 0, width - 1)
    rows = np.clip(np.floor(points[:, 1] + 0.5).astype(int), 0, height - 1)
    dots = (field_x[rows, cols] * d[0] + field_y[rows, cols] * d[1]) / length
    return dots.mean() + min(0.5 * height / length - 1, 0), (dots > threshold).mean()


def random_heatmaps(rng, channels=3, shape=(23, 31)):
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    maps = np.zeros((channels, *shape))
    for c in range(channels):
        for _ in range(rng.integers(1, 8)):
            x, y = rng.uniform(-1, shape[1]), rng.uniform(-1, shape[0])
            sigma = rng.uniform(0.6, 2.5)
            maps[c] = np.maximum(maps[c], rng.uniform(0.1, 1) * np.exp(
                -((cols - x) ** 2 + (rows - y) ** 2) / (2 * sigma ** 2)))
        maps[c] += rng.uniform(0, 0.05, shape)
    return maps.astype(np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_find_peaks_matches_reference(seed):
    rng = np.random.default_rng(seed)
    heatmaps = random_heatmaps(rng)
    found = find_peaks(heatmaps, np.float32(0.05))
    expected = reference_peaks(heatmaps, 0.05)
    assert len(found) == len(expected) > 0
    np.testing.assert_allclose(found, expected, atol=1e-4)


def test_find_peaks_gives_one_peak_per_plateau_and_reaches_the_border():
    rng = np.random.default_rng(7)
    heatmaps = np.round(rng.uniform(0, 1, (2, 15, 17)), 1).astype(np.float32)  # many ties
    found = find_peaks(heatmaps, np.float32(0.05))
    np.testing.assert_allclose(found, reference_peaks(heatmaps, 0.05), atol=1e-5)
    plateau = np.zeros((1, 6, 6), np.float32)
    plateau[0, 2:4, 2:4] = 0.5
    corner = np.zeros((1, 6, 6), np.float32)
    corner[0, 0, 0] = 0.7
    assert len(find_peaks(plateau, np.float32(0.05))) == 1
    np.testing.assert_allclose(find_peaks(corner, np.float32(0.05)), [[0, 0, 0.7, 0]])


def test_sub_cell_refinement_is_exact_for_a_gaussian():
    rng = np.random.default_rng(3)
    poses = np.zeros((1, 20, 3))
    poses[0, :, 0] = rng.uniform(2, 37, 20)
    poses[0, :, 1] = rng.uniform(2, 27, 20)
    poses[0, :, 2] = 1
    heatmaps = render_heatmaps(poses, (30, 40), sigma=1.0)[:-1]
    found = find_peaks(heatmaps, np.float32(0.05))
    assert len(found) == 20
    np.testing.assert_allclose(found[:, :2], poses[0, :, :2], atol=1e-3)


def test_number_of_samples_follows_openpose():
    # d in grid cells, times the stride 8, gives input pixels: sqrt(5 * 4) ~ 4.5 -> 5 (floor of
    # the clip), sqrt(5 * 80) = 20, sqrt(5 * 160) ~ 28 -> 25.
    assert number_of_samples(0.5, 0.0, 8.0) == 5
    assert number_of_samples(-3.0, 10.0, 8.0) == 20
    assert number_of_samples(0.0, 20.0, 8.0) == 25
    assert number_of_samples(2.0, 1.0, 8.0) == 9  # sqrt(80) ~ 8.94


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("min_fraction", [0.0, 0.5, 0.8, 0.95])
def test_line_integral_matches_reference(seed, min_fraction):
    rng = np.random.default_rng(seed)
    fields = rng.normal(0.2, 0.6, (4, 20, 36)).astype(np.float32)
    starts = rng.uniform(-2, 37, (300, 2)).astype(np.float32)
    ends = np.where(rng.uniform(size=(300, 1)) < 0.5, starts + rng.normal(0, 3, (300, 2)),
                    rng.uniform(-2, 37, (300, 2))).astype(np.float32)
    ends[:5] = starts[:5]  # zero length
    channels_x = rng.integers(0, 2, 300) * 2
    scores, passed = score_segments(fields, starts, ends, channels_x, channels_x + 1, 8.0, 0.05,
                                    min_fraction)
    for s in range(300):
        score, fraction = reference_line_integral(
            fields[channels_x[s]], fields[channels_x[s] + 1], starts[s], ends[s], 8.0, 0.05)
        assert passed[s] == (fraction >= min_fraction)
        if passed[s]:
            assert scores[s] == pytest.approx(score, abs=1e-5)
    if min_fraction > 0:
        assert 0 < passed.sum() < 300  # both outcomes are exercised


def test_line_integral_of_an_aligned_field_and_the_long_segment_penalty():
    field_x = np.full((20, 100), 0.6, np.float32)
    field_y = np.full((20, 100), 0.8, np.float32)
    assert line_integral(field_x, field_y, 1.0, 1.0, 4.0, 5.0, 8.0, 0.05, 0.95) == pytest.approx((1.0, True))
    # 30 cells long on a 20-row frame: penalty 0.5 * 20 / 30 - 1 = -2/3.
    score, passed = line_integral(field_x, field_y, 1.0, 1.0, 19.0, 25.0, 8.0, 0.05, 0.95)
    assert score == pytest.approx(1.0 - 2.0 / 3.0, abs=1e-6) and passed
    score, passed = line_integral(field_x, field_y, 4.0, 5.0, 1.0, 1.0, 8.0, 0.05, 0.0)
    assert score == pytest.approx(-1.0) and passed
    assert line_integral(field_x, field_y, 4.0, 5.0, 1.0, 1.0, 8.0, 0.05, 0.8) == (-np.inf, False)


def test_score_limb_pairs_matches_scoring_every_pair():
    from staf_deploy.kernels import score_limb_pairs

    rng = np.random.default_rng(7)
    fields = rng.normal(0.3, 0.5, (4, 20, 30)).astype(np.float32)
    peaks = np.concatenate([np.c_[rng.uniform(0, 29, (n, 1)), rng.uniform(0, 19, (n, 1)),
                                  np.ones((n, 1)), np.full((n, 1), k)]
                            for k, n in enumerate((5, 0, 7))]).astype(np.float32)
    offsets = np.array([0, 5, 5, 12])
    limb_a, limb_b = np.array([0, 2, 0]), np.array([2, 0, 1])
    channels_x, channels_y = np.array([0, 2, 0]), np.array([1, 3, 1])
    limb, peak_a, peak_b, scores = score_limb_pairs(
        peaks, offsets, limb_a, limb_b, fields, channels_x, channels_y, 12.0, 8.0, 0.05, 0.5)
    expected = []
    for l in range(3):
        for i in range(offsets[limb_a[l]], offsets[limb_a[l] + 1]):
            for j in range(offsets[limb_b[l]], offsets[limb_b[l] + 1]):
                if np.hypot(*(peaks[j, :2] - peaks[i, :2])) > 12.0:
                    continue
                score, passed = line_integral(fields[channels_x[l]], fields[channels_y[l]],
                                              *peaks[i, :2], *peaks[j, :2], 8.0, 0.05, 0.5)
                if passed and score > 0:
                    expected.append((l, i, j, score))
    assert len(expected) > 3  # the test exercises kept pairs
    assert list(zip(limb, peak_a, peak_b)) == [e[:3] for e in expected]
    np.testing.assert_allclose(scores, [e[3] for e in expected], rtol=1e-6)
    pruned = score_limb_pairs(peaks, offsets, limb_a, limb_b, fields, channels_x, channels_y,
                              3.0, 8.0, 0.05, 0.5)[0]
    assert len(pruned) < len(limb)


def test_score_pose_links_matches_scoring_every_link():
    from staf_deploy.kernels import score_pose_links

    rng = np.random.default_rng(3)
    fields = rng.normal(0.5, 0.5, (6, 20, 30)).astype(np.float32)
    previous = np.c_[rng.uniform(0, 29, (2, 4, 1)), rng.uniform(0, 19, (2, 4, 1)),
                     rng.integers(0, 2, (2, 4, 1))].astype(np.float32)
    current = np.c_[rng.uniform(0, 29, (3, 4, 1)), rng.uniform(0, 19, (3, 4, 1)),
                    rng.integers(0, 2, (3, 4, 1))].astype(np.float32)
    tracks, people = np.array([0, 0, 1, 1, 1]), np.array([0, 2, 0, 1, 2])
    link_from, link_to = np.array([0, 1, 3]), np.array([1, 1, 2])
    reach = np.array([30.0, 8.0, 30.0, 30.0, 5.0])
    pair, link, scores = score_pose_links(fields, previous, current, tracks, people, link_from,
                                          link_to, reach, 8.0, 0.05, 0.3)
    expected = []
    for p, (t, q) in enumerate(zip(tracks, people)):
        for l, (a, b) in enumerate(zip(link_from, link_to)):
            start, end = previous[t, a], current[q, b]
            if start[2] <= 0 or end[2] <= 0 or np.hypot(*(end[:2] - start[:2])) > reach[p]:
                continue
            score, passed = line_integral(fields[2 * l], fields[2 * l + 1], *start[:2],
                                          *end[:2], 8.0, 0.05, 0.3)
            if passed and score > 0.05:
                expected.append((p, l, score))
    assert len(expected) > 2
    assert list(zip(pair, link)) == [e[:2] for e in expected]
    np.testing.assert_allclose(scores, [e[2] for e in expected], rtol=1e-6)


def test_compile_seconds_counts_compiling_and_not_running_a_compiled_kernel():
    @njit
    def twice(value):
        return 2 * value

    with compile_seconds() as compiling:
        assert twice(2) == 4
    assert compiling() > 0
    with compile_seconds() as compiling:
        assert twice(3) == 6
    assert compiling() == 0.0
