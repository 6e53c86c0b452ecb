"""Exact ground-truth fields from known poses: keypoint heatmaps, PAFs and TAFs.

Everything is in GRID coordinates, the network's output grid (stride 8): the cell at row i,
column j has its centre at (x=j, y=i). Poses are (N, K, 3) arrays of [x, y, visible]; only
keypoints with visible > 0 are drawn. The same functions make oracle fields for the decoder
tests and training targets for the network.
"""

import numpy as np


def render_heatmaps(poses, grid_hw, sigma):
    """(K+1, h, w) float32: a Gaussian of std `sigma` (grid cells) per visible keypoint, the
    max over people, then a background channel 1 - max over the keypoint channels."""
    poses = np.asarray(poses, dtype=np.float64)
    height, width = grid_hw
    num_keypoints = poses.shape[1]
    rows, cols = np.mgrid[0:height, 0:width]
    maps = np.zeros((num_keypoints + 1, height, width), dtype=np.float32)
    for person in poses:
        for k, (x, y, visible) in enumerate(person):
            if visible <= 0:
                continue
            gaussian = np.exp(-((cols - x) ** 2 + (rows - y) ** 2) / (2.0 * sigma * sigma))
            np.maximum(maps[k], gaussian, out=maps[k])
    maps[-1] = np.clip(1.0 - maps[:-1].max(axis=0, initial=0.0), 0.0, 1.0)
    return maps


def render_segment_field(starts, ends, grid_hw, width):
    """(2, h, w) float32: the unit vector start -> end on every cell within distance `width` of
    the segment (a capsule), averaged over the segments covering a cell. Segments are (S, 2)
    arrays of [x, y]; zero-length segments have no direction and draw nothing."""
    height, grid_width = grid_hw
    total = np.zeros((2, height, grid_width), dtype=np.float64)
    count = np.zeros((height, grid_width), dtype=np.int32)
    for (x0, y0), (x1, y1) in zip(np.asarray(starts, np.float64), np.asarray(ends, np.float64)):
        dx, dy = x1 - x0, y1 - y0
        length = np.hypot(dx, dy)
        if length < 1e-6:
            continue
        # Only the cells of the segment's box grown by the width can be within reach.
        col0 = max(0, int(np.ceil(min(x0, x1) - width)))
        col1 = min(grid_width - 1, int(np.floor(max(x0, x1) + width)))
        row0 = max(0, int(np.ceil(min(y0, y1) - width)))
        row1 = min(height - 1, int(np.floor(max(y0, y1) + width)))
        if col0 > col1 or row0 > row1:
            continue
        rows, cols = np.mgrid[row0:row1 + 1, col0:col1 + 1]
        ux, uy = dx / length, dy / length
        along = np.clip((cols - x0) * ux + (rows - y0) * uy, 0.0, length)
        inside = np.hypot(cols - (x0 + along * ux), rows - (y0 + along * uy)) <= width
        window = (slice(row0, row1 + 1), slice(col0, col1 + 1))
        total[0][window][inside] += ux
        total[1][window][inside] += uy
        count[window][inside] += 1
    field = np.zeros((2, height, grid_width), dtype=np.float32)
    covered = count > 0
    field[:, covered] = total[:, covered] / count[covered]
    return field


def _pair_fields(start_poses, end_poses, pairs, grid_hw, width, channels):
    start_poses = np.asarray(start_poses, dtype=np.float64)
    end_poses = np.asarray(end_poses, dtype=np.float64)
    if channels is None:
        channels = [(2 * i, 2 * i + 1) for i in range(len(pairs))]
    fields = np.zeros((2 * len(pairs), *grid_hw), dtype=np.float32)
    for (a, b), (channel_x, channel_y) in zip(pairs, channels):
        present = (start_poses[:, a, 2] > 0) & (end_poses[:, b, 2] > 0)
        field = render_segment_field(
            start_poses[present, a, :2], end_poses[present, b, :2], grid_hw, width)
        fields[channel_x], fields[channel_y] = field
    return fields


def render_pafs(poses, limbs, grid_hw, width, channels=None):
    """(2*len(limbs), h, w) float32 Part Affinity Fields: limb (a, b) points from keypoint a to
    keypoint b of the same person. `channels` gives each limb's (x, y) channel pair (a
    skeleton's "paf_channels"); by default limb i uses channels 2i, 2i+1."""
    return _pair_fields(poses, poses, limbs, grid_hw, width, channels)


def render_tafs(prev_poses, poses, links, grid_hw, width):
    """(2*len(links), h, w) float32 Temporal Affinity Fields: link i = (a, b) points from
    keypoint a at t-1 to keypoint b at t of the same person (prev_poses[n] and poses[n] are the
    same person), in channels 2i, 2i+1. A keypoint that did not move draws nothing for a
    k -> k link (topology A), since it has no direction."""
    return _pair_fields(prev_poses, poses, links, grid_hw, width, None)
