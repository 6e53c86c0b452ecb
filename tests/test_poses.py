"""Pose assembly (Algorithm 1) on exact fields and on hand-made candidates."""

import numpy as np

from oracle_sequences import GRID_HW, SKELETON, Walker, oracle_fields, sequence_poses
from staf_deploy.card import Skeleton
from staf_deploy.poses import Decoder, DecoderOptions, LimbCandidates, assemble_poses
from staf_deploy.skeletons import taf_links

DECODER = Decoder(Skeleton.from_dict(SKELETON), 8)


def test_decodes_every_person_of_exact_fields():
    walkers = [Walker(x=10, feet_y=42, height=18), Walker(x=32, feet_y=40, height=15),
               Walker(x=50, feet_y=25, height=11), Walker(x=70, feet_y=44, height=20)]
    poses = sequence_poses(walkers, 4)[3]
    assert (poses[:, :, 2] > 0).all()
    heatmaps, pafs, _ = oracle_fields(poses, np.zeros_like(poses), taf_links(SKELETON, "B"))
    keypoints, scores = DECODER(heatmaps, pafs)
    assert keypoints.shape == (4, 18, 3) and scores.shape == (4,)
    # Confidence is the peak cell's value: at most half a cell off per axis, so >= exp(-0.25).
    assert (keypoints[:, :, 2] >= np.exp(-0.25) - 1e-6).all()
    # Each decoded person is one walker, all 18 keypoints within 1.5 input pixels.
    errors = np.linalg.norm(keypoints[:, None, :, :2] - poses[None, :, :, :2], axis=-1).max(axis=-1)
    assert sorted(errors.argmin(axis=1)) == [0, 1, 2, 3]
    assert errors.min(axis=1).max() < 1.5 / 8
    # OpenPose's score: every limb's samples all lie on its own field, so each limb scores 1
    # and a person scores (sum of confidences + 19) / 18.
    openpose = Decoder(Skeleton.from_dict(SKELETON), 8, DecoderOptions(person_score="openpose"))
    keypoints, scores = openpose(heatmaps, pafs)
    np.testing.assert_allclose(scores, (keypoints[:, :, 2].sum(axis=1) + 19) / 18, atol=1e-5)
    # The keypoints score: the confidences summed over the skeleton's 18 keypoints.
    summed = Decoder(Skeleton.from_dict(SKELETON), 8, DecoderOptions(person_score="keypoints"))
    keypoints, scores = summed(heatmaps, pafs)
    np.testing.assert_allclose(scores, keypoints[:, :, 2].sum(axis=1) / 18, atol=1e-5)


def test_empty_fields_give_no_people():
    num_keypoints = len(SKELETON["keypoints"])
    keypoints, scores = DECODER(np.zeros((num_keypoints + 1, *GRID_HW), np.float32),
                                np.zeros((38, *GRID_HW), np.float32))
    assert keypoints.shape == (0, num_keypoints, 3) and scores.shape == (0,)


def candidates(rows):
    rows = np.array(rows, dtype=np.float64).reshape(-1, 4)
    return LimbCandidates(rows[:, 0].astype(np.int64), rows[:, 1].astype(np.int64),
                          rows[:, 2].astype(np.int64), rows[:, 3].astype(np.float32))


# A chain skeleton 0-1-2-3 and peaks [x, y, confidence, keypoint].
CHAIN = [[0, 1], [1, 2], [2, 3]]
PEAKS = np.array([[0, 0, 1, 0], [1, 0, 1, 1], [2, 0, 1, 2], [3, 0, 1, 3],
                  [0, 5, 1, 0], [1, 5, 1, 1], [2, 5, 1, 2], [3, 5, 1, 3]], np.float32)


def test_two_halves_merge_into_one_person():
    # Limbs 0-1 and 2-3 make two partial persons; the limb 1-2 joins them, no keypoint clashes.
    found = candidates([[0, 0, 1, 0.9], [2, 2, 3, 0.8], [1, 1, 2, 0.7]])
    keypoints, scores = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=3, min_person_score=0.4,
                                       person_score="openpose")
    assert len(keypoints) == 1
    np.testing.assert_array_equal(keypoints[0, :, 0], [0, 1, 2, 3])
    assert scores[0] == np.float32((4 + 0.9 + 0.8 + 0.7) / 4)
    _, scores = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=3, min_person_score=0.4,
                               person_score="keypoints")
    assert scores[0] == np.float32(4 / 4)


def test_a_whole_person_outranks_a_confident_fragment():
    # Person A: all four keypoints, weak limbs; person B: three keypoints, strong limbs. By
    # OpenPose's mean score B comes first; by the summed keypoint confidence, A does.
    found = candidates([[0, 0, 1, 0.3], [1, 1, 2, 0.3], [2, 2, 3, 0.3],
                        [0, 4, 5, 1.0], [1, 5, 6, 1.0]])
    openpose, scores = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=3, min_person_score=0.4,
                                      person_score="openpose")
    assert openpose[0, 0, 1] == 5 and scores[0] > scores[1]
    whole_first, scores = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=3, min_person_score=0.4,
                                         person_score="keypoints")
    assert whole_first[0, 0, 1] == 0 and (whole_first[0, :, 2] > 0).all()
    np.testing.assert_allclose(scores, [4 / 4, 3 / 4])


def test_stronger_candidates_win_and_each_slot_takes_one_peak():
    # Two people; a cross candidate 1(top) -> 2(bottom) is weaker than the true ones, so it finds
    # both slots taken and is ignored. A person of two keypoints is dropped (min_parts 3).
    found = candidates([[0, 0, 1, 0.9], [1, 1, 2, 0.9], [2, 2, 3, 0.9], [1, 1, 6, 0.5],
                        [0, 4, 5, 0.95], [1, 5, 6, 0.85], [2, 6, 7, 0.8]])
    keypoints, _ = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=3, min_person_score=0.4,
                                  person_score="openpose")
    assert len(keypoints) == 2
    np.testing.assert_array_equal(np.sort(keypoints[:, 0, 1]), [0, 5])
    for person in keypoints:
        assert (person[:, 1] == person[0, 1]).all()
    keypoints, _ = assemble_poses(PEAKS, candidates([[0, 0, 1, 0.9]]), CHAIN, 4,
                                  min_parts=3, min_person_score=0.4, person_score="openpose")
    assert len(keypoints) == 0


def test_persons_with_a_keypoint_in_common_do_not_merge():
    # Person A holds peaks 0,1,2 (keypoints 0,1,2); person B holds 6 (keypoint 2) and 7; a
    # candidate 1 -> 6 would join them but both have a keypoint 2, so they stay apart.
    found = candidates([[0, 0, 1, 0.9], [1, 1, 2, 0.9], [2, 6, 7, 0.9], [1, 1, 6, 0.8]])
    keypoints, _ = assemble_poses(PEAKS, found, CHAIN, 4, min_parts=2, min_person_score=0.4,
                                  person_score="openpose")
    assert len(keypoints) == 2
    np.testing.assert_array_equal((keypoints[:, :, 2] > 0).sum(axis=1), [3, 2])


def test_limbs_longer_than_a_plausible_limb_are_not_scored():
    from staf_deploy.poses import DecoderOptions

    # A person taller than the grid (46 cells): its thighs and shins are longer than 0.35 of it.
    poses = sequence_poses([Walker(x=40, feet_y=90, height=100)], 1)[0]
    poses[:, :, 2] = (poses[:, :, 1] >= 1) & (poses[:, :, 1] <= GRID_HW[0] - 2)
    heatmaps, pafs, _ = oracle_fields(poses, np.zeros_like(poses), taf_links(SKELETON, "B"))
    everything = Decoder(DECODER.skeleton, 8, DecoderOptions(max_limb_length=10.0))(heatmaps, pafs)
    pruned = DECODER(heatmaps, pafs)
    assert (everything.keypoints[:, :, 2] > 0).sum() > (pruned.keypoints[:, :, 2] > 0).sum()
