"""The shipped recurrent model cannot lock a person out: after its state loses the person, the
person is found again within 2 frames.

Real footage (cam01.mp4, two people moving a lot), the shipped Model II-B on the CPU provider.
The reference is the same run with its state left alone; the state is either zeroed (except
`started`, so the graph does not take its first-frame path) or has one person's region erased
in every field it carries.
"""

import numpy as np
import onnxruntime as ort
import pytest

from conftest import REPO, SHARED_DATA
from staf_deploy.poses import Decoder
from staf_deploy.step import NetworkStep
from staf_deploy.video import open_video

MODEL = REPO / "models" / "staf-II-B-coco18.onnx"
HEIGHT = 256
WARM_UP, LOST_AT, WITHIN = 6, 6, 2  # corrupt the state going into frame 6; found by frame 7


@pytest.fixture(scope="module")
def frames():
    source = open_video(SHARED_DATA / "cam01.mp4")
    return [frame for _, _, frame in source.frames(start=20, max_frames=LOST_AT + WITHIN)]


def run(frames, corrupt=None):
    """Poses (grid coordinates) of every frame; `corrupt(state arrays, poses so far)` edits the
    state before frame LOST_AT."""
    network = NetworkStep(MODEL, provider="cpu", height=HEIGHT)
    decoder = Decoder.from_card(network.card)
    poses = []
    for index, frame in enumerate(frames):
        if index == LOST_AT and corrupt is not None:
            arrays = [value.numpy() for value in network.states[0]]
            corrupt(arrays, poses[-1])
            network.states[0] = [ort.OrtValue.ortvalue_from_numpy(a) for a in arrays]
        fields = network(frame)
        keypoints, _ = decoder(fields.heatmaps, fields.pafs)
        poses.append(keypoints)
    return poses


def found(person, people, tolerance=1.5):
    """Whether someone in `people` has most of `person`'s keypoints within `tolerance` cells."""
    seen = person[:, 2] > 0
    for other in people:
        both = seen & (other[:, 2] > 0)
        close = np.linalg.norm(other[both, :2] - person[both, :2], axis=1) < tolerance
        if close.sum() >= 0.6 * seen.sum():
            return True
    return False


def large_people(poses):
    return [p for p in poses if (p[:, 2] > 0).sum() >= 10]


def erase(arrays, person, margin=2):
    """Zero the box around a person (grid cells) in every spatial state tensor."""
    visible = person[person[:, 2] > 0, :2]
    (x0, y0), (x1, y1) = np.floor(visible.min(0)) - margin, np.ceil(visible.max(0)) + margin
    for array in arrays:
        if array.ndim == 4:
            array[..., max(int(y0), 0):int(y1) + 1, max(int(x0), 0):int(x1) + 1] = 0


def test_people_come_back_after_the_state_is_zeroed(frames):
    reference = run(frames)
    people = large_people(reference[-1])
    assert len(people) >= 2

    def zero(arrays, _):
        for array in arrays:
            if array.ndim == 4:
                array[:] = 0  # `started` stays 1: not a first frame

    corrupted = run(frames, zero)
    for person in people:
        assert found(person, corrupted[LOST_AT + WITHIN - 1])


def test_a_person_erased_from_the_state_comes_back(frames):
    reference = run(frames)
    people = large_people(reference[LOST_AT - 1])
    assert len(people) >= 2
    for lost in people:
        corrupted = run(frames, lambda arrays, _, lost=lost: erase(arrays, lost))
        later = large_people(reference[LOST_AT + WITHIN - 1])
        back = [p for p in later if found(p, [lost], tolerance=4)]  # the same person later on
        assert back and found(back[0], corrupted[LOST_AT + WITHIN - 1])
