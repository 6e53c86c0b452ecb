"""The frames between two processed ones (TrackOptions.stride): people interpolated, none
invented."""

import numpy as np

from .poses import Poses
from .results import FrameResult, Person


def interpolated_frame(before, after, index, time):
    """The FrameResult of frame `index` (at `time` seconds), which lies between the processed
    frames `before` and `after` (FrameResults) and was not run.

    A person of `before` whose id `after` also has gets each keypoint found on both sides,
    linear in time between the two (confidence too); a keypoint found on one side only is
    left out, and so is a person with no keypoint found on both sides. A person on one side
    only is not written.
    """
    span = after.time - before.time
    # Where the times do not move on (frames given without them), frame numbers stand in.
    weight = (time - before.time) / span if span > 0 else \
        (index - before.index) / (after.index - before.index)
    later = {person.id: person for person in after.people}
    people = []
    for person in before.people:
        if person.id in later:
            found = _between(person, later[person.id], weight)
            if found is not None:
                people.append(found)
    keypoints = np.stack([person.keypoints for person in people]) if people else \
        np.zeros((0, *after.detections.keypoints.shape[1:]), np.float32)
    scores = np.array([person.score for person in people], np.float32)
    return FrameResult(index=index, time=time, people=people,
                       detections=Poses(keypoints, scores), network_ran=False)


def _between(first, second, weight):
    """`first` moved `weight` of the way to `second` (the same id), keypoint by keypoint; None
    where no keypoint is found in both."""
    both = (first.keypoints[:, 2] > 0) & (second.keypoints[:, 2] > 0)
    if not both.any():
        return None
    keypoints = np.zeros_like(first.keypoints)
    keypoints[both] = (1 - weight) * first.keypoints[both] + weight * second.keypoints[both]
    return Person(id=first.id, score=(1 - weight) * first.score + weight * second.score,
                  keypoints=keypoints, interpolated=True)
