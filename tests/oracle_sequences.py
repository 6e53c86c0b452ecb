"""Synthetic multi-person sequences on the COCO-18 skeleton, with their exact fields.

People are walkers: a frontal, human-shaped pose of a given height, swinging arms and legs,
moving at a constant velocity, present from `start` to `end`. Visibility is decided here, so that
exact fields are well posed:
- a keypoint is visible only in the grid's interior (1 <= x <= w-2, 1 <= y <= h-2), where its
  peak has the neighbours the sub-cell fit needs;
- a taller (nearer) person hides every keypoint of a shorter one that lies within
  OCCLUSION_MARGIN of its box, which also keeps same-type keypoints of two people far enough apart
  that their Gaussians do not bend each other's peaks.
All coordinates are grid coordinates (stride 8): cell (i, j) has its centre at (x=j, y=i).
"""

from dataclasses import dataclass

import numpy as np

from staf_export.field_rendering import render_heatmaps, render_pafs, render_tafs
from staf_deploy.skeletons import SKELETONS

SKELETON = SKELETONS["COCO-18"]
GRID_HW = (46, 82)  # a 368 x 656 input at stride 8
STRIDE = 8
SIGMA = 1.0
LIMB_WIDTH = 1.0
OCCLUSION_MARGIN = 3.5

# COCO-18 keypoints of a person standing facing the camera, in units of its height: x from the
# body's midline (the person's right on the image's left), y up from the feet (0) to the crown (-1).
TEMPLATE = np.array([
    [0.00, -0.90],                                  # nose
    [0.00, -0.80],                                  # neck
    [-0.12, -0.79], [-0.16, -0.62], [-0.18, -0.46],  # right shoulder, elbow, wrist
    [0.12, -0.79], [0.16, -0.62], [0.18, -0.46],     # left shoulder, elbow, wrist
    [-0.07, -0.50], [-0.08, -0.27], [-0.08, -0.02],  # right hip, knee, ankle
    [0.07, -0.50], [0.08, -0.27], [0.08, -0.02],     # left hip, knee, ankle
    [-0.03, -0.93], [0.03, -0.93],                   # right eye, left eye
    [-0.07, -0.91], [0.07, -0.91],                   # right ear, left ear
])
# How far each keypoint swings forward (+1) or back (-1) with the gait phase, in heights.
SWING = np.zeros_like(TEMPLATE)
SWING[[3, 4], 0] = [0.04, 0.08]
SWING[[6, 7], 0] = [-0.04, -0.08]
SWING[[9, 10], 0] = [-0.05, -0.09]
SWING[[12, 13], 0] = [0.05, 0.09]


@dataclass
class Walker:
    x: float            # midline at frame `start`
    feet_y: float       # feet at frame `start`
    height: float       # grid cells, feet to crown
    vx: float = 0.0     # cells per frame
    vy: float = 0.0
    start: int = 0      # first frame present
    end: int = 10**9    # first frame absent
    gait: float = 0.35  # radians of gait phase per frame; 0 = not swinging

    def pose(self, frame):
        """(K, 2) keypoint positions at `frame`, or None when not present."""
        if not self.start <= frame < self.end:
            return None
        elapsed = frame - self.start
        centre = np.array([self.x + self.vx * elapsed, self.feet_y + self.vy * elapsed])
        phase = np.sin(self.gait * elapsed)
        return centre + self.height * (TEMPLATE + phase * SWING)


def sequence_poses(walkers, num_frames, grid_hw=GRID_HW):
    """(T, N, K, 3) [x, y, visible] ground-truth poses, person n = walkers[n] in every frame."""
    height, width = grid_hw
    num_keypoints = len(TEMPLATE)
    poses = np.zeros((num_frames, len(walkers), num_keypoints, 3), dtype=np.float64)
    nearest_first = sorted(range(len(walkers)), key=lambda n: (-walkers[n].height, n))
    for t in range(num_frames):
        boxes = []
        for n in nearest_first:
            positions = walkers[n].pose(t)
            if positions is None:
                continue
            x, y = positions[:, 0], positions[:, 1]
            visible = (x >= 1) & (x <= width - 2) & (y >= 1) & (y <= height - 2)
            for x0, y0, x1, y1 in boxes:
                visible &= ~((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
            poses[t, n, :, :2] = positions
            poses[t, n, :, 2] = visible
            if visible.any():
                boxes.append((x[visible].min() - OCCLUSION_MARGIN, y[visible].min() - OCCLUSION_MARGIN,
                              x[visible].max() + OCCLUSION_MARGIN, y[visible].max() + OCCLUSION_MARGIN))
    return poses


def oracle_fields(poses, prev_poses, taf_links, grid_hw=GRID_HW, skeleton=SKELETON):
    """Exact float32 heatmaps (K+1, h, w), PAFs (2*limbs, h, w) and TAFs (2*links, h, w)."""
    heatmaps = render_heatmaps(poses, grid_hw, SIGMA)
    pafs = render_pafs(poses, skeleton["limbs"], grid_hw, LIMB_WIDTH, skeleton["paf_channels"])
    tafs = render_tafs(prev_poses, poses, taf_links, grid_hw, LIMB_WIDTH)
    return heatmaps, pafs, tafs


def sequence_fields(poses, taf_links, grid_hw=GRID_HW):
    """Yields (heatmaps, pafs, tafs) per frame of a (T, N, K, 3) sequence; frame 0 has no TAFs."""
    previous = np.zeros_like(poses[0])
    for current in poses:
        yield oracle_fields(current, previous, taf_links, grid_hw)
        previous = current


# Scenarios: lists of walkers on the 46 x 82 grid, with their length in frames.

def crossing():
    """Two people cross; the farther one is hidden by the nearer for a few frames."""
    return [Walker(x=12, feet_y=42, height=18, vx=2.0),
            Walker(x=70, feet_y=37, height=14, vx=-2.0, gait=0.5)], 30


def enter_leave_still():
    """One person walks in from the left, one walks out on the right, one stands still."""
    return [Walker(x=-6, feet_y=40, height=16, vx=1.5, vy=-0.1),
            Walker(x=64, feet_y=30, height=13, vx=1.8, vy=0.05),
            Walker(x=36, feet_y=24, height=12, gait=0.0)], 30


def still_person_occluded():
    """A person standing still is hidden for a few frames by one walking past in front."""
    return [Walker(x=40, feet_y=30, height=13, gait=0.0),
            Walker(x=4, feet_y=44, height=20, vx=3.0),
            Walker(x=70, feet_y=40, height=15, vx=-0.8, start=4, end=26)], 26


def parallel_walkers():
    """Three people walking side by side without meeting: one enters, one leaves the frame."""
    return [Walker(x=-5, feet_y=44, height=17, vx=1.6, vy=-0.1),
            Walker(x=30, feet_y=24, height=12, vx=1.0, vy=0.05, gait=0.25),
            Walker(x=62, feet_y=40, height=15, vx=1.4, gait=0.5)], 30


def crowd():
    """Six people walking in different directions, some crossing, one arriving late."""
    return [Walker(x=10, feet_y=44, height=19, vx=1.2),
            Walker(x=72, feet_y=38, height=15, vx=-1.4, vy=-0.1),
            Walker(x=30, feet_y=22, height=11, vx=0.6, vy=0.05, gait=0.2),
            Walker(x=60, feet_y=17, height=10, vx=-0.5),
            Walker(x=45, feet_y=44, height=17, vx=-0.7, vy=-0.2, gait=0.25),
            Walker(x=-4, feet_y=30, height=12, vx=1.6, start=6)], 30


def spread_out(num_people, grid_hw=GRID_HW, height=7.0):
    """`num_people` small people on a regular layout, each swinging its limbs and drifting
    slowly inside its own slot (up to 40 on the 46 x 82 grid, all visible, for ~100 frames)."""
    rows = int(np.ceil(np.sqrt(num_people * grid_hw[0] / grid_hw[1] / 2.0)))
    columns = int(np.ceil(num_people / rows))
    slot_w, slot_h = (grid_hw[1] - 4) / columns, (grid_hw[0] - 4) / rows
    rng = np.random.default_rng(num_people)
    walkers = []
    for n in range(num_people):
        row, column = divmod(n, columns)
        walkers.append(Walker(x=2 + slot_w * (column + 0.5),
                              feet_y=2 + slot_h * row + 0.5 * (slot_h + height), height=height,
                              vx=rng.uniform(-0.01, 0.01), vy=rng.uniform(-0.01, 0.01),
                              gait=rng.uniform(0.1, 0.4)))
    return walkers
