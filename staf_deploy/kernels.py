"""Numba kernels of the decoder: heatmap peaks and the line-integral affinity score.

Coordinates are grid coordinates: cell (row i, column j) has its centre at (x=j, y=i).
"""

import math

import numpy as np
from numba import njit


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
