"""Synthetic shot changes and synthetic non-changes made from the shared clips and stills.

Each maker returns a list of BGR frames and the indices of the frames that start a new shot
(empty for a non-cut). Non-cuts are the things a camera does inside one shot: exposure steps
and ramps, a flare moving over the picture, shake, a fast pan, something large passing close to
the lens. Cuts are concatenations of different clips, and jumps inside a pan over a still.
"""

import cv2
import numpy as np


def read_frames(path, count, start=0):
    capture = cv2.VideoCapture(str(path))
    frames = []
    index = 0
    while len(frames) < count:
        ok, frame = capture.read()
        if not ok:
            break
        if index >= start:
            frames.append(frame)
        index += 1
    capture.release()
    return frames


def with_gain(frame, gain):
    return np.clip(frame.astype(np.float32) * gain, 0, 255).astype(np.uint8)


def gain_step(frames, gain, at=None):
    at = len(frames) // 2 if at is None else at
    return [frame if i < at else with_gain(frame, gain) for i, frame in enumerate(frames)]


def gain_ramp(frames, gain, over=5):
    """The gain goes from 1 to `gain` over `over` frames in the middle of the clip."""
    start = len(frames) // 2 - over // 2
    return [with_gain(frame, 1 + (gain - 1) * min(max(i - start + 1, 0) / over, 1.0))
            for i, frame in enumerate(frames)]


def with_flare(frame, centre, radius):
    """A sun flare: a white disc of `radius` px, fading out over another fifth of it, added."""
    height, width = frame.shape[:2]
    reach = 1.2 * radius  # no light beyond: the rest of the frame is left as it is
    top, left = max(int(centre[1] - reach), 0), max(int(centre[0] - reach), 0)
    bottom = min(int(np.ceil(centre[1] + reach)) + 1, height)
    right = min(int(np.ceil(centre[0] + reach)) + 1, width)
    rows, cols = np.mgrid[top:bottom, left:right]
    distance = np.hypot(cols - centre[0], rows - centre[1])
    light = np.clip(5.0 - 5.0 * distance / radius + 1.0, 0, 1)[..., None] * 255
    flared = frame.copy()
    flared[top:bottom, left:right] = np.clip(frame[top:bottom, left:right].astype(np.float32)
                                             + light, 0, 255).astype(np.uint8)
    return flared


def moving_flare(frames, radius=200, appear_at=None):
    """A flare sweeping across the frame (appearing at once at `appear_at`, if given)."""
    height, width = frames[0].shape[:2]
    out = []
    for i, frame in enumerate(frames):
        if appear_at is not None and i < appear_at:
            out.append(frame)
            continue
        t = i / max(len(frames) - 1, 1)
        out.append(with_flare(frame, (width * (0.2 + 0.6 * t), height * 0.3), radius))
    return out


def shaken(frames, translation=0.03, degrees=3.0, seed=0, start=0):
    """Each frame from `start` on moved by a random translation (a fraction of the width) and
    rotation."""
    random = np.random.default_rng(seed)
    height, width = frames[0].shape[:2]
    out = list(frames[:start])
    for frame in frames[start:]:
        dx, dy = random.uniform(-translation, translation, 2) * width
        matrix = cv2.getRotationMatrix2D((width / 2, height / 2), random.uniform(-degrees, degrees), 1.0)
        matrix[:, 2] += (dx, dy)
        out.append(cv2.warpAffine(frame, matrix, (width, height), borderMode=cv2.BORDER_REFLECT))
    return out


def pan(image, count, size=(640, 480), speed=0.04, start=0.0):
    """A camera panning across a still: crops of `size` moving `speed` of the crop width a frame."""
    height, width = image.shape[:2]
    crop_w, crop_h = size
    scale = max(crop_h / height, (crop_w * (1 + speed * count)) / width, 1.0)
    image = cv2.resize(image, (int(np.ceil(width * scale)), int(np.ceil(height * scale))))
    frames = []
    for i in range(count):
        x = int(round((start + i) * speed * crop_w))
        frames.append(image[:crop_h, x:x + crop_w].copy())
    return frames


def passing_occluder(frames, occluder, coverage=0.6):
    """Something large and close to the lens (a still, scaled to `coverage` of the width) sliding
    in from the left, one frame at a time, until it covers that much of the picture."""
    height, width = frames[0].shape[:2]
    occluder_width = int(width * coverage)
    occluder = cv2.resize(occluder, (occluder_width, height))
    out = []
    for i, frame in enumerate(frames):
        shown = int(occluder_width * min(1.0, (i + 1) / len(frames)))
        frame = frame.copy()
        if shown:
            frame[:, :shown] = occluder[:, occluder_width - shown:]
        out.append(frame)
    return out


def fit(frames, size):
    return [cv2.resize(frame, size, interpolation=cv2.INTER_AREA) for frame in frames]


def concatenation(*clips):
    """The clips one after another (resized to the first one's size) and where each one starts."""
    size = clips[0][0].shape[1::-1]
    frames, cuts = [], []
    for clip in clips:
        if frames:
            cuts.append(len(frames))
        frames += fit(clip, size)
    return frames, cuts
