"""Numba kernels of the decoder: heatmap peaks and the line-integral affinity score.

Coordinates are grid coordinates: cell (row i, column j) has its centre at (x=j, y=i).
Each kernel is compiled on its first call in an install and cached on disk (cache=True);
compile_seconds measures that one-off.
"""

import math
from contextlib import contextmanager

import numpy as np
from numba import njit
from numba.core.event import TimingListener, install_listener


# What every fps figure STAF prints leaves out: the one-off costs, timed apart.
FPS_LEAVES_OUT = "model loading and Numba compiling left out"


@contextmanager
def compile_seconds():
    """Yields a function: the seconds Numba has spent compiling kernels inside the block (0
    where it loaded them all from its cache, as it does after a first run)."""
    listener = TimingListener()
    with install_listener("numba:compile", listener):
        yield lambda: listener.duration if listener.done else 0.0


@njit(cache=True)
def _log_parabola_offset(left, centre, right):
    """Where the parabola through (-1, ln left), (0, ln centre), (1, ln right) peaks; exact for a
    sampled Gaussian. 0 when a side is not positive or the log-values are not concave."""
    if left <= 0.0 or right <= 0.0:
        return 0.0
    log_left, log_centre, log_right = math.log(left), math.log(centre), math.log(right)
    curvature = log_left - 2.0 * log_centre + log_right
    if curvature >= 0.0:
        return 0.0
    return min(0.5, max(-0.5, 0.5 * (log_left - log_right) / curvature))


@njit(cache=True)
def find_peaks(heatmaps, threshold):
    """Peaks of each heatmap channel: cells above `threshold` that are the maximum of their 3x3
    neighbourhood (ties go to the later cell in raster order, so a plateau gives one peak),
    refined to sub-cell precision by a log-parabola fit along x and along y.

    heatmaps: (C, h, w) float32. Returns (P, 4) float32 rows [x, y, value, channel], ordered by
    channel, then raster order.
    """
    channels, height, width = heatmaps.shape
    peaks = np.empty((channels * height * width, 4), dtype=np.float32)
    count = 0
    for c in range(channels):
        heatmap = heatmaps[c]
        for i in range(height):
            for j in range(width):
                value = heatmap[i, j]
                if value <= threshold:
                    continue
                is_peak = True
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        ni, nj = i + di, j + dj
                        if (di == 0 and dj == 0) or ni < 0 or nj < 0 or ni >= height or nj >= width:
                            continue
                        neighbour = heatmap[ni, nj]
                        later = di > 0 or (di == 0 and dj > 0)
                        if neighbour > value or (later and neighbour == value):
                            is_peak = False
                if not is_peak:
                    continue
                dx = 0.0
                if 0 < j < width - 1:
                    dx = _log_parabola_offset(heatmap[i, j - 1], value, heatmap[i, j + 1])
                dy = 0.0
                if 0 < i < height - 1:
                    dy = _log_parabola_offset(heatmap[i - 1, j], value, heatmap[i + 1, j])
                peaks[count, 0] = j + dx
                peaks[count, 1] = i + dy
                peaks[count, 2] = value
                peaks[count, 3] = c
                count += 1
    return peaks[:count].copy()


@njit(cache=True)
def number_of_samples(dx, dy, stride):
    """OpenPose STAF's count: round(sqrt(5 * max|d|)) clipped to 5..25, d in input pixels."""
    longest = max(abs(dx), abs(dy)) * stride
    return min(25, max(5, int(math.floor(math.sqrt(5.0 * longest) + 0.5))))


def _visiting_strides(most):
    """Per sample count n, the stride (from n // 2 + 1 up) that is coprime with n."""
    strides = np.ones(most + 1, dtype=np.int64)
    for n in range(2, most + 1):
        stride = n // 2 + 1
        while math.gcd(stride, n) != 1:
            stride += 1
        strides[n] = stride
    return strides


VISITING_STRIDES = _visiting_strides(25)


@njit(cache=True)
def line_integral(field_x, field_y, x0, y0, x1, y1, stride, threshold, min_fraction):
    """omega(p, q): the mean over samples of the segment p -> q of the field (nearest cell) dotted
    with the unit direction, plus OpenPose's long-segment penalty min(0.5*h/|q-p| - 1, 0).

    Returns (score, passed): passed when at least `min_fraction` of the samples have a dot above
    `threshold`. Sampling stops as soon as that is out of reach, and the score is then -inf.
    The samples are visited middle first, then spread out (a stride coprime with their count),
    not from the start: the start of a wrong pair sits on its own person's field, its middle
    usually between people, so most wrong pairs fail within the first few samples. A
    zero-length segment has no samples above.
    """
    height, width = field_x.shape
    dx, dy = x1 - x0, y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length < 1e-6:
        return 0.0, min_fraction <= 0.0
    ux, uy = dx / length, dy / length
    samples = number_of_samples(dx, dy, stride)
    needed = min_fraction * samples
    spread = VISITING_STRIDES[samples]
    total = 0.0
    below = 0
    for visit in range(samples):
        s = (samples // 2 + visit * spread) % samples
        t = s / (samples - 1)
        j = min(width - 1, max(0, int(math.floor(x0 + t * dx + 0.5))))
        i = min(height - 1, max(0, int(math.floor(y0 + t * dy + 0.5))))
        dot = ux * field_x[i, j] + uy * field_y[i, j]
        total += dot
        if dot <= threshold:
            below += 1
            if samples - below < needed:
                return -math.inf, False
    penalty = min(0.5 * height / length - 1.0, 0.0)
    return total / samples + penalty, True


@njit(cache=True)
def score_segments(fields, starts, ends, channels_x, channels_y, stride, threshold, min_fraction):
    """line_integral for many segments at once: segment s runs starts[s] -> ends[s] ((S, 2)
    arrays of [x, y]) over field channels (channels_x[s], channels_y[s]) of `fields` (C, h, w).

    Returns (scores (S,) float32, passed (S,) bool).
    """
    count = starts.shape[0]
    scores = np.empty(count, dtype=np.float32)
    passed = np.empty(count, dtype=np.bool_)
    for s in range(count):
        scores[s], passed[s] = line_integral(
            fields[channels_x[s]], fields[channels_y[s]],
            starts[s, 0], starts[s, 1], ends[s, 0], ends[s, 1], stride, threshold, min_fraction)
    return scores, passed


@njit(cache=True)
def score_limb_pairs(peaks, offsets, limb_a, limb_b, fields, channels_x, channels_y, max_length,
                     stride, threshold, min_fraction):
    """line_integral over every pair (peak i of keypoint a, peak j of keypoint b) of every limb
    l = (limb_a[l], limb_b[l]) at most `max_length` apart, on field channels (channels_x[l],
    channels_y[l]); peaks are find_peaks rows, keypoint k's in offsets[k]:offsets[k+1].

    Returns (limb, peak_a, peak_b, score) of the pairs that pass with a positive score.
    """
    total = 0
    for l in range(limb_a.shape[0]):
        a, b = limb_a[l], limb_b[l]
        total += (offsets[a + 1] - offsets[a]) * (offsets[b + 1] - offsets[b])
    limb = np.empty(total, dtype=np.int64)
    peak_a = np.empty(total, dtype=np.int64)
    peak_b = np.empty(total, dtype=np.int64)
    scores = np.empty(total, dtype=np.float32)
    reach = max_length * max_length
    n = 0
    for l in range(limb_a.shape[0]):
        field_x, field_y = fields[channels_x[l]], fields[channels_y[l]]
        for i in range(offsets[limb_a[l]], offsets[limb_a[l] + 1]):
            for j in range(offsets[limb_b[l]], offsets[limb_b[l] + 1]):
                dx, dy = peaks[j, 0] - peaks[i, 0], peaks[j, 1] - peaks[i, 1]
                if dx * dx + dy * dy > reach:
                    continue
                score, passed = line_integral(field_x, field_y, peaks[i, 0], peaks[i, 1],
                                              peaks[j, 0], peaks[j, 1], stride, threshold,
                                              min_fraction)
                if passed and score > 0:
                    limb[n], peak_a[n], peak_b[n], scores[n] = l, i, j, score
                    n += 1
    return limb[:n].copy(), peak_a[:n].copy(), peak_b[:n].copy(), scores[:n].copy()


@njit(cache=True)
def score_pose_links(fields, previous, current, pair_track, pair_person, link_from, link_to,
                     reach, stride, threshold, min_fraction):
    """TAF links between poses: for each pair p (tracklet pair_track[p] of `previous`, person
    pair_person[p] of `current`, both (M or N, K, 3) [x, y, confidence]) and each link l
    (keypoint link_from[l] at t-1 -> link_to[l] at t, field channels 2l, 2l+1) whose two
    keypoints are present and at most reach[p] apart, line_integral over `fields`.

    Returns (pair, link, score) of the links that pass with a score above `threshold`.
    """
    count = pair_track.shape[0] * link_from.shape[0]
    pair = np.empty(count, dtype=np.int64)
    link = np.empty(count, dtype=np.int64)
    scores = np.empty(count, dtype=np.float32)
    n = 0
    for p in range(pair_track.shape[0]):
        t, q = pair_track[p], pair_person[p]
        limit = reach[p] * reach[p]
        for l in range(link_from.shape[0]):
            a, b = link_from[l], link_to[l]
            if previous[t, a, 2] <= 0 or current[q, b, 2] <= 0:
                continue
            x0, y0, x1, y1 = previous[t, a, 0], previous[t, a, 1], current[q, b, 0], current[q, b, 1]
            if (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0) > limit:
                continue
            score, passed = line_integral(fields[2 * l], fields[2 * l + 1], x0, y0, x1, y1,
                                          stride, threshold, min_fraction)
            if passed and score > threshold:
                pair[n], link[n], scores[n] = p, l, score
                n += 1
    return pair[:n].copy(), link[:n].copy(), scores[:n].copy()
