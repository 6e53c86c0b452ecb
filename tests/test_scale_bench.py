"""The scale benchmarks' own arithmetic: the band read off the accuracy-by-size curve, and the
teacher reference's tracks linked by box overlap."""

import numpy as np
import pytest

from bench.adaptive_scale import link_by_overlap
from bench.scale_band import band_of, curve


def bins_with(oks, people=20):
    edges = 2.0 ** np.arange(4, 4 + len(oks) + 1)
    return [{"from": lo, "to": hi, "people": people, "mean_oks": v}
            for lo, hi, v in zip(edges, edges[1:], oks)]


def test_the_band_is_the_run_of_sizes_within_a_share_of_the_best():
    # bins from 16-32 px up to 1024-2048 px
    oks = [0.0, 0.2, 0.6, 0.7, 0.7, 0.3, 0.1]
    low, high, best, smooth = band_of(bins_with(oks), share=0.8)
    assert smooth == pytest.approx([0.0667, 0.2667, 0.5, 0.6667, 0.5667, 0.3667, 0.1667],
                                   abs=1e-3)
    # The peak is 128-256 (0.667); 256-512 stays within 80 % of it (0.567), 64-128 not (0.5).
    assert (low, high) == (128, 512) and best == pytest.approx(np.sqrt(128 * 256))


def test_sparse_bins_do_not_make_the_band():
    bins = bins_with([0.0, 0.2, 0.6, 0.7, 0.7, 0.3, 0.1])
    bins[0].update(people=2, mean_oks=0.99)  # two lucky people do not make a peak
    low, high, best, _ = band_of(bins, share=0.8)
    assert low >= 32 and best > 64


def test_the_curve_bins_people_by_size_and_counts_keypoints_by_type():
    seen = np.zeros(17, bool)
    seen[[5, 6, 15]] = True  # both shoulders, the left ankle
    placed = seen.copy()
    placed[6] = False
    rows = [{"size": 100.0, "oks": 0.5, "seen": seen, "placed": placed},
            {"size": 110.0, "oks": 0.7, "seen": seen, "placed": seen}]
    (only,) = curve(rows)
    assert only["people"] == 2 and only["mean_oks"] == pytest.approx(0.6)
    assert only["placed"]["shoulders"] == pytest.approx(3 / 4)
    assert only["placed"]["ankles"] == 1.0 and only["placed"]["knees"] == 0.0


def test_teacher_boxes_take_the_id_of_the_box_they_overlap_most():
    previous = [(7, np.array([0, 0, 10, 10.0])), (9, np.array([20, 0, 30, 10.0]))]
    boxes = np.array([[21, 0, 31, 10], [1, 1, 11, 11], [50, 50, 60, 60]], np.float32)
    assert link_by_overlap(boxes, previous).tolist() == [9, 7, -1]
    # Two boxes over one: the better overlap takes the id, the other is someone new.
    crowded = np.array([[0, 0, 10, 10], [2, 0, 12, 10]], np.float32)
    assert link_by_overlap(crowded, previous[:1]).tolist() == [7, -1]
    assert link_by_overlap(boxes, []).tolist() == [-1, -1, -1]
