"""The appearance descriptor: colour histograms of torso and legs around the keypoints."""

import numpy as np

from staf_deploy.appearance import BINS, describe, part_keypoints, similarity
from staf_deploy.card import Skeleton
from staf_deploy.skeletons import SKELETONS

SKELETON = SKELETONS["COCO-18"]
PARTS = part_keypoints(Skeleton.from_dict(SKELETON))


def person_at(x, top=20, height=120):
    """COCO-18 keypoints of a standing person, shoulders at `top` + 20 % of `height`."""
    keypoints = np.zeros((18, 3), np.float32)
    rows = {2: 0.2, 5: 0.2, 8: 0.5, 11: 0.5, 9: 0.75, 12: 0.75, 10: 1.0, 13: 1.0}
    for k, fraction in rows.items():
        side = -1 if k in (2, 8, 9, 10) else 1
        keypoints[k] = [x + side * 12, top + fraction * height, 1.0]
    return keypoints


def dressed(shirt, trousers, x=60):
    frame = np.full((160, 240, 3), 128, np.uint8)
    frame[20 + 24:20 + 60, x - 20:x + 20] = shirt
    frame[20 + 60:20 + 120, x - 20:x + 20] = trousers
    return frame


def test_the_same_clothes_look_the_same_and_other_clothes_do_not():
    person = person_at(60)[None]
    red_blue = describe(dressed((0, 0, 200), (200, 0, 0)), person, PARTS)
    assert red_blue.shape == (1, 2, BINS)
    np.testing.assert_allclose(red_blue.sum(axis=-1), 1.0, rtol=1e-5)
    brighter = describe(dressed((0, 0, 230), (230, 0, 0)), person, PARTS)
    green_black = describe(dressed((0, 200, 0), (20, 20, 20)), person, PARTS)
    assert similarity(red_blue, red_blue)[0, 0] > 0.999
    assert similarity(red_blue, brighter)[0, 0] > 0.85
    assert similarity(red_blue, green_black)[0, 0] < 0.6


def test_a_part_without_keypoints_is_left_out():
    legs_only = person_at(60)
    legs_only[[2, 5]] = 0
    legs_only[[8, 11], 2] = 0  # no hips either: the torso has no keypoints
    looks = describe(dressed((0, 0, 200), (200, 0, 0)), legs_only[None], PARTS)
    assert looks[0, 0].sum() == 0 and looks[0, 1].sum() > 0
    # Compared on the legs alone.
    full = describe(dressed((0, 200, 0), (200, 0, 0)), person_at(60)[None], PARTS)
    assert similarity(looks, full)[0, 0] > 0.9  # the shirts differ: a torso would pull it down
    assert similarity(looks, np.zeros_like(full))[0, 0] == 0
    assert similarity(looks[:0], full).shape == (0, 1)
