"""Training of Models II and III: the recurrent stage in Image and Video Mode, then the TAF block.

No registry carries human keypoint annotations, so labels come from the product itself: Model I
(the pretrained six-stage PAF network), the teacher, labels real footage. Its six-stage heatmaps
and PAFs are the distillation targets for the spatial outputs (optionally computed at a larger
input scale and resampled to the student's grid), and its decoded poses, with identities, give
the TAF targets rendered with the paper's Omega.

Every frame of the training footage is labelled once (`Footage`); training samples windows of
it, as the paper's phases do:
- Image Mode: one frame, the shared-weight recurrent stage applied k times from stage 1's
  fields, each iteration supervised;
- Video Mode: T frames 1 to 1 + max_skip apart in one random crop, unrolled from a first frame
  in Image Mode, with truncated back-propagation through the recurrent state. Identities come
  from conservative frame-to-frame matching; a person without a sure match is masked out of the
  TAF loss. Moved stills and frames (the paper's Video Mode augmentation: a smooth random
  similarity transform; labels move with it) have exact identities.
- Recovery: at random frames the incoming state is zeroed, blurred, shifted or has a person's
  region erased, and the targets stay the teacher's, so that the state cannot lock a person
  out.

Image Mode samples and recovery are options (`TrainingConfig`), off in the defaults: at this
budget neither paid (docs/training/README.md, "Model II: what each change gave").

Model II trains in two phases, as in the paper: first the recurrent PAF and heatmap stage, then,
with that locked, the TAF block on the student's own fields. Model III's PAFs and TAFs come from
one block, which the paper keeps unlocked throughout: first that block and the heatmap branch on
both losses, then the TAF block alone (`train`). The backbone, stage 1 and the
first layer's depthwise filters of each trained branch stay as they were (pretrained, or the
TAF block's initial ones), so the backbone features' share of those layers is a fixed filtering
computed without gradients (`FeatureShares`), which makes a training step several times cheaper.
"""

import pickle
import time
from dataclasses import asdict, dataclass, field, fields

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from staf_deploy.card import Skeleton
from staf_deploy.poses import Decoder, DecoderOptions
from .field_rendering import render_tafs
from .footage import HELD_OUT, MORE_SCENES, TRAINING_STILLS, TRAINING_VIDEOS
from .network import FEATURE_CHANNELS, STRIDE, check_first_frame_depth


@dataclass
class TrainingConfig:
    model_type: str = "II"
    topology: str = "B"
    seed: int = 0
    # The defaults are run B of docs/training/README.md, the first of the four runs whose
    # weight average is the shipped Model II-B: Image Mode and recovery augmentation are there
    # to turn on, but did not pay at this budget.
    recurrent_stage: int = 3  # the pretrained stage the recurrent stage starts as
    first_frame_depth: int = 1  # a first frame runs the pretrained stages 1 to this
    more_scenes: bool = False  # also train on MORE_SCENES
    spatial_steps: int = 1000  # phase 1: the recurrent stage
    taf_steps: int = 200  # phase 2: the TAF block on the student's own fields
    sequence_length: int = 8
    bptt_length: int = 8  # truncated back-propagation: the state is detached every this many frames
    learning_rate: float = 2e-4  # the paper's Video Mode rate is 4e-5 over 300k steps; ours are few
    betas: tuple = (0.9, 0.999)
    # No weight decay: Adam normalises its gradient, and next to these tiny distillation
    # gradients it shrank the pretrained weights steadily (the first layer's by half in 1,000
    # steps at 5e-4), which cost more than all the training gained.
    weight_decay: float = 0.0
    image_mode_share: float = 0.0  # of the phase 1 samples: one frame, refined 5 times
    image_mode_training_iterations: int = 5
    image_mode_iterations: int = 1  # k of a first frame at inference (the card's)
    recovery_probability: float = 0.0  # of a window: one frame's incoming state corrupted
    foreground_weight: float = 0.0  # extra field-loss weight where the teacher sees a person
    teacher_scale: float = 1.0  # the teacher sees the frame this much larger
    crop_cells: tuple = (32, 40)  # a window's crop of the grid, (rows, columns)
    moved_frames: int = 8  # frames of a Video Mode augmentation sequence
    moved_per_still: int = 8  # such sequences per still
    moved_per_video: int = 6  # and per training video, from random frames
    max_skip: int = 3
    taf_width: float = 1.0  # grid cells: the PAF's half-width at stride 8
    label_threshold: float = 0.2  # keypoint confidence a label needs
    label_min_keypoints: int = 6
    match_distance: float = 1.5  # grid cells: mean keypoint distance of a sure match
    mask_margin: int = 2  # grid cells around an unsure person left out of the TAF loss
    scale_range: tuple = (0.7, 1.3)
    rotation_range: tuple = (-20.0, 30.0)
    max_translation: float = 50.0

    def __post_init__(self):
        check_first_frame_depth(self.first_frame_depth, self.recurrent_stage)
        if self.model_type == "III" and (self.image_mode_iterations != 1 or self.image_mode_share):
            raise ValueError("Model III has no Image Mode: its first frame runs stage 1 once")

    def labelling(self):
        """What decides the labels: these fields and the footage (a labelled-footage cache is
        valid for these)."""
        keys = ("seed", "moved_frames", "teacher_scale", "moved_per_still", "moved_per_video",
                "label_threshold", "label_min_keypoints", "scale_range", "rotation_range",
                "max_translation")
        footage = [list(item) for item in self.videos() + TRAINING_STILLS + HELD_OUT]
        return {**{key: describe(self)[key] for key in keys}, "footage": footage}

    def videos(self):
        """The training videos: (file, scale, first frame, frames)."""
        return TRAINING_VIDEOS + (MORE_SCENES if self.more_scenes else [])


# -- labels ---------------------------------------------------------------------------------

@dataclass
class Labeller:
    """Model I's spatial stages: a frame's features at the student's scale, the teacher's fields
    on the student's grid and the teacher's decoded poses in grid coordinates."""
    model_one: torch.nn.Module
    config: TrainingConfig
    # OpenPose's rules, which labelled the shipped Models II-B and III-B, so that their commands
    # (models/README.md) still make the same labels under the runtime's newer defaults.
    options: DecoderOptions = field(default_factory=DecoderOptions.openpose)

    def __post_init__(self):
        self.decoder = Decoder(Skeleton.from_dict(self.model_one.skeleton), STRIDE, self.options)

    @torch.no_grad()
    def __call__(self, frame_bgr):
        """frame_bgr: H x W x 3 with H, W multiples of the stride."""
        features = self.backbone(frame_bgr)
        scale = self.config.teacher_scale
        if scale == 1.0:
            pafs, heatmaps = self.model_one.multi_stage(features)
            heatmaps, pafs = heatmaps[0].numpy(), pafs[0].numpy()
            keypoints, _ = self.decoder(heatmaps, pafs)
            return features[0].numpy(), pafs, heatmaps, keypoints
        height, width = frame_bgr.shape[:2]
        size = (round(width * scale / STRIDE) * STRIDE, round(height * scale / STRIDE) * STRIDE)
        large = cv2.resize(frame_bgr, size, interpolation=cv2.INTER_CUBIC)
        pafs, heatmaps = self.model_one.multi_stage(self.backbone(large))
        heatmaps, pafs = heatmaps[0].numpy(), pafs[0].numpy()
        keypoints, _ = self.decoder(heatmaps, pafs)
        grid = features.shape[2:]
        factor = np.array([grid[1] / heatmaps.shape[2], grid[0] / heatmaps.shape[1]])
        keypoints[..., :2] = (keypoints[..., :2] + 0.5) * factor - 0.5
        return (features[0].numpy(), resample_fields(pafs, grid),
                resample_fields(heatmaps, grid), keypoints)

    def backbone(self, frame_bgr):
        image = torch.from_numpy(np.ascontiguousarray(frame_bgr[None]))
        return self.model_one.backbone(image.permute(0, 3, 1, 2).float().contiguous())

    def sure_poses(self, keypoints):
        return sure_poses(keypoints, self.config.label_threshold, self.config.label_min_keypoints)


def sure_poses(keypoints, threshold, min_keypoints):
    """Keypoints confident enough to be labels, of the people with enough of them; and the
    other people as they were."""
    poses = keypoints.copy()
    poses[poses[..., 2] < threshold] = 0
    sure = (poses[..., 2] > 0).sum(axis=1) >= min_keypoints
    return poses[sure], keypoints[~sure]


def resample_fields(fields, grid):
    """(C, h', w') -> (C, h, w) by area averaging, as multi-scale fields are combined."""
    resized = F.interpolate(torch.from_numpy(fields)[None], size=tuple(grid), mode="area")
    return resized[0].numpy()


@dataclass
class Footage:
    """Every frame of one labelled source at grid resolution (float16 to halve the memory).

    `tracks` is set where identities are exact (moved stills): (T, N, K, 3), person n the same
    in every frame; otherwise identities come from matching `sure` poses frame to frame."""
    source: str
    features: np.ndarray  # (T, 864, h, w)
    pafs: np.ndarray  # (T, 2*limbs, h, w): the teacher's
    heatmaps: np.ndarray  # (T, K+1, h, w): the teacher's
    sure: list  # per frame (N, K, 3) poses good enough to be labels
    unsure: list  # per frame (M, K, 3) people left out of the TAF loss
    tracks: np.ndarray = None


def pad_to_stride(frame):
    height, width = frame.shape[:2]
    padded = np.zeros((-(-height // STRIDE) * STRIDE, -(-width // STRIDE) * STRIDE, 3), np.uint8)
    padded[:height, :width] = frame
    return padded


def label_frames(source, frames, labeller, tracks=None, unsure_tracks=None):
    """Footage of consecutive frames; `tracks` (T, N, K, 3) and `unsure_tracks` (per frame
    poses) replace the teacher's own poses where the identities are known."""
    labelled, sure, unsure = [], [], []
    for frame in frames:
        features, pafs, heatmaps, keypoints = labeller(pad_to_stride(frame))
        labelled.append((features, pafs, heatmaps))
        good, bad = labeller.sure_poses(keypoints)
        sure.append(good)
        unsure.append(bad)
    if tracks is not None:
        sure, unsure = list(tracks), [np.asarray(u, np.float32) for u in unsure_tracks]
    stack = lambda index: np.stack([frame[index] for frame in labelled]).astype(np.float16)
    return Footage(source, stack(0), stack(1), stack(2), sure, unsure, tracks)


def moved_footage(source, image, labeller, config, rng):
    """The paper's Video Mode augmentation of one frame: exact identities."""
    image = pad_to_stride(image)
    _, _, _, keypoints = labeller(image)
    sure, unsure = labeller.sure_poses(keypoints)
    grid = (image.shape[0] // STRIDE, image.shape[1] // STRIDE)
    frames, tracks, masked = [], [], []
    for matrix in similarity_path(rng, config.moved_frames, image.shape[:2], config):
        frames.append(cv2.warpAffine(image, matrix, (image.shape[1], image.shape[0]),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        tracks.append(move_poses(sure, matrix, grid))
        masked.append(move_poses(unsure, matrix, grid))
    return label_frames(source, frames, labeller, np.stack(tracks), masked)


def similarity_path(rng, length, image_size, config):
    """2x3 affine matrices moving smoothly from the identity to a random similarity."""
    height, width = image_size
    scale = rng.uniform(*config.scale_range)
    angle = rng.uniform(*config.rotation_range)
    shift = rng.uniform(-config.max_translation, config.max_translation, size=2)
    matrices = []
    for t in range(length):
        a = t / max(length - 1, 1)
        matrix = cv2.getRotationMatrix2D((width / 2, height / 2), a * angle, 1 + a * (scale - 1))
        matrix[:, 2] += a * shift
        matrices.append(matrix)
    return matrices


def move_poses(poses, matrix, grid):
    """Poses in grid coordinates through an affine map of image pixels; off-grid -> absent."""
    moved = np.array(poses, np.float32).reshape(-1, *np.shape(poses)[1:])
    pixels = (moved[..., :2] + 0.5) * STRIDE - 0.5
    pixels = pixels @ matrix[:, :2].T + matrix[:, 2]
    absent = moved[..., 2] <= 0
    moved[..., :2] = (pixels + 0.5) / STRIDE - 0.5
    inside = (moved[..., 0] >= 0) & (moved[..., 0] <= grid[1] - 1) & \
             (moved[..., 1] >= 0) & (moved[..., 1] <= grid[0] - 1)
    moved[~inside | absent] = 0
    return moved


def match_people(previous, current, max_distance):
    """Conservative identity matching: mutual nearest neighbours by mean keypoint distance over
    shared keypoints, closer than max_distance, and the runner-up at least twice as far."""
    if len(previous) == 0 or len(current) == 0:
        return {}
    distance = np.full((len(current), len(previous)), np.inf)
    for i, person in enumerate(current):
        for j, other in enumerate(previous):
            shared = (person[:, 2] > 0) & (other[:, 2] > 0)
            if shared.sum() >= 3:
                distance[i, j] = np.linalg.norm(person[shared, :2] - other[shared, :2],
                                                axis=1).mean()
    matches = {}
    for i in range(len(current)):
        j = int(np.argmin(distance[i]))
        if distance[i, j] > max_distance or int(np.argmin(distance[:, j])) != i:
            continue
        others = np.delete(distance[i], j)
        if len(others) and others.min() < 2 * distance[i, j]:
            continue
        matches[i] = j
    return matches


def chain_identities(sure, unsure, max_distance):
    """(T, N, K, 3) tracks of the people matched surely through every frame, and per frame the
    poses to mask: the unsure ones and every sure one that did not chain."""
    unsure = [list(people) for people in unsure]
    chains = [[i] for i in range(len(sure[0]))]
    for t in range(1, len(sure)):
        by_previous = {j: i for i, j in match_people(sure[t - 1], sure[t], max_distance).items()}
        kept = []
        for chain in chains:
            if chain[-1] in by_previous:
                kept.append(chain + [by_previous[chain[-1]]])
            else:
                unsure[t - 1].append(sure[t - 1][chain[-1]])
        chained = {chain[-1] for chain in kept}
        unsure[t] += [sure[t][i] for i in range(len(sure[t])) if i not in chained]
        chains = kept
    tracks = np.zeros((len(sure), len(chains), *sure[0].shape[1:]), np.float32)
    for n, chain in enumerate(chains):
        for t, index in enumerate(chain):
            tracks[t, n] = sure[t][index]
    return tracks, unsure


def box_mask(mask, people, margin):
    for person in people:
        found = person[person[:, 2] > 0]
        if len(found) == 0:
            continue
        x0, y0 = np.floor(found[:, :2].min(axis=0)).astype(int) - margin
        x1, y1 = np.ceil(found[:, :2].max(axis=0)).astype(int) + margin
        mask[max(y0, 0):max(y1 + 1, 0), max(x0, 0):max(x1 + 1, 0)] = 0


@dataclass
class Window:
    """One training sample: frames of a footage, cropped, with everything the losses need."""
    features: torch.Tensor  # (T, 864, h, w) float32
    pafs: torch.Tensor
    heatmaps: torch.Tensor
    tracks: np.ndarray  # (T, N, K, 3) in the crop's grid coordinates
    taf_mask: torch.Tensor  # (T, 1, h, w)

    def taf_targets(self, links, width):
        """(T, 2*links, h, w): the paper's Omega from each person at t-1 to itself at t (the
        first frame links each person to itself: no motion)."""
        grid = tuple(self.features.shape[2:])
        return torch.from_numpy(np.stack([
            render_tafs(self.tracks[max(t - 1, 0)], self.tracks[t], links, grid, width)
            for t in range(len(self.tracks))]))


def make_window(footage, frames, crop, config):
    """The frames (indices) of a footage in a crop (row, column, rows, columns) of its grid."""
    y, x, rows, columns = crop
    if footage.tracks is not None:
        tracks, unsure = footage.tracks[frames], [footage.unsure[t] for t in frames]
    else:
        tracks, unsure = chain_identities([footage.sure[t] for t in frames],
                                          [footage.unsure[t] for t in frames],
                                          config.match_distance)
    masks = np.ones((len(frames), 1, *footage.features.shape[2:]), np.float32)
    for mask, people in zip(masks, unsure):
        box_mask(mask[0], people, config.mask_margin)
    tracks = move_poses(tracks.reshape(-1, *tracks.shape[2:]),
                        np.array([[1.0, 0, -x * STRIDE], [0, 1.0, -y * STRIDE]]),
                        (rows, columns)).reshape(tracks.shape)
    region = (slice(None), slice(None), slice(y, y + rows), slice(x, x + columns))
    tensor = lambda array: torch.from_numpy(array[frames][region].astype(np.float32))
    return Window(tensor(footage.features), tensor(footage.pafs), tensor(footage.heatmaps),
                  tracks, torch.from_numpy(masks[region]))


def sample_window(footage, length, config, rng):
    """`length` frames 1 + skip apart (skip 0..max_skip) in a random crop; a moved still's
    frames in order."""
    count = len(footage.features)
    if length == 1:
        frames = [int(rng.integers(count))]
    elif footage.tracks is not None:
        frames = list(range(min(length, count)))
    else:
        step = 1 + int(rng.integers(0, config.max_skip + 1))
        step = min(step, max((count - 1) // max(length - 1, 1), 1))
        start = int(rng.integers(0, count - step * (length - 1)))
        frames = list(range(start, start + step * length, step))
    height, width = footage.features.shape[2:]
    rows, columns = min(config.crop_cells[0], height), min(config.crop_cells[1], width)
    y, x = int(rng.integers(0, height - rows + 1)), int(rng.integers(0, width - columns + 1))
    return make_window(footage, frames, (y, x, rows, columns), config)


def find_file(folders, name):
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"{name} is in none of {', '.join(map(str, folders))} "
                            "(bench/fetch_footage.py fetches the Pose2Sim clips)")


def read_video(path, scale, start=0, count=None):
    capture = cv2.VideoCapture(str(path))
    capture.set(cv2.CAP_PROP_POS_FRAMES, start)
    frames = []
    while count is None or len(frames) < count:
        ok, frame = capture.read()
        if not ok:
            break
        if scale != 1.0:
            frame = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        frames.append(frame)
    return frames


def build_dataset(folders, labeller, config, videos=TRAINING_VIDEOS, stills=TRAINING_STILLS,
                  log=print):
    """Labelled footage: every frame of the training videos, and moved stills and frames."""
    rng = np.random.default_rng(config.seed)
    footage, started = [], time.perf_counter()
    for name, scale, start, count in videos:
        frames = read_video(find_file(folders, name), scale, start, count)
        footage.append(label_frames(f"{name} x{scale} frames {start}-{start + len(frames) - 1}",
                                    frames, labeller))
        for _ in range(config.moved_per_video):
            index = int(rng.integers(len(frames)))
            footage.append(moved_footage(f"{name} x{scale} frame {index} moved", frames[index],
                                         labeller, config, rng))
        log(f"{name} x{scale}: {len(footage)} labelled sources "
            f"({time.perf_counter() - started:.0f} s)")
    for name, scale in stills:
        image = cv2.imread(str(find_file(folders, name)))
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        for _ in range(config.moved_per_still):
            footage.append(moved_footage(f"{name} moved", image, labeller, config, rng))
    log(f"{len(footage)} labelled sources, {sum(len(f.features) for f in footage)} frames "
        f"({time.perf_counter() - started:.0f} s)")
    return footage


# -- the student's forward pass in training ---------------------------------------------------

class FeatureShares:
    """The backbone features' share of a branch's first layer, whose depthwise filters over the
    features are frozen: that filtering is computed once, without gradients; only the
    pointwise weights (trained) act on it."""

    def __init__(self, branch, features, start):
        layer = branch.layers[0]
        with torch.no_grad():
            kernel = layer.depthwise.kernel_size[0]
            self.filtered = F.conv2d(features, layer.depthwise.weight[start:start + FEATURE_CHANNELS],
                                     None, 1, kernel // 2, groups=FEATURE_CHANNELS)
        self.layer, self.start = layer, start

    def share(self, bias):
        weight = self.layer.pointwise.weight[:, self.start:self.start + FEATURE_CHANNELS]
        return F.conv2d(self.filtered, weight, self.layer.pointwise.bias if bias else None)


class StudentFrames:
    """Model II's or III's recurrent stage and TAF block on cached features, the same functions
    as the exported step (tested against StafStep), at a fraction of the cost."""

    def __init__(self, step, features):
        self.step, self.features = step, features  # (1, 864, h, w)
        stage, fields = step.stages[1], step.paf_channels + step.heatmap_channels
        # Where V^t and V^{t-1} sit in the inputs of the PAF branch and the TAF residual:
        # (L, K, V) and (V^{t-1}, V^t, L^{t-1}, L^t, R^{t-1}) in Model II,
        # (L^{t-1}, V^t, V^{t-1}, R^{t-1}) for both in Model III.
        if step.model_type == "III":
            current, self.memory_slot = step.paf_channels, step.paf_channels + FEATURE_CHANNELS
            self.paf_share = FeatureShares(stage.paf, features, current)
            self.taf_current = FeatureShares(step.taf.residual, features, current)
        else:
            self.memory_slot = 0
            self.paf_share = FeatureShares(stage.paf, features, fields)
            self.taf_current = FeatureShares(step.taf.residual, features, FEATURE_CHANNELS)
        self.heatmap_share = FeatureShares(stage.heatmap, features, fields)
        self._memories = None

    def first_frame_fields(self):
        """The pretrained first-frame path (frozen), before any Image Mode iteration."""
        with torch.no_grad():
            return self.step.pretrained_first_frame(self.features)

    def recurrent(self, prev_pafs, prev_heatmaps):
        """Model II: psi_L then psi_K."""
        stage = self.step.stages[1]
        pafs = stage.paf.from_shares(
            [stage.paf.share(torch.cat([prev_pafs, prev_heatmaps], 1), 0),
             self.paf_share.share(bias=True)])
        return pafs, self.heatmaps(pafs, prev_heatmaps)

    def heatmaps(self, pafs, prev_heatmaps):
        branch = self.step.stages[1].heatmap
        return branch.from_shares([branch.share(torch.cat([pafs, prev_heatmaps], 1), 0),
                                   self.heatmap_share.share(bias=True)])

    def memories(self):
        """This frame's features as the next frame's V^{t-1}: their share of the TAF block
        (and in Model III of the PAF branch), as the step's state carries them."""
        if self._memories is None:
            branches = [self.step.taf.residual]
            if self.step.model_type == "III":
                branches.append(self.step.stages[1].paf)
            self._memories = [FeatureShares(branch, self.features, self.memory_slot)
                              for branch in branches]
        return [memory.share(bias=False) for memory in self._memories]

    def taf_memory(self):
        return self.memories()[0]

    def tafs(self, prev_memory, prev_pafs, pafs, prev_tafs):
        """Model II's TAF block."""
        branch = self.step.taf.residual
        start = 2 * FEATURE_CHANNELS
        shares = [prev_memory, self.taf_current.share(bias=True),
                  branch.share(torch.cat([prev_pafs, pafs, prev_tafs], 1), start)]
        return self.step.taf(pafs, shares)

    def fields_and_tafs(self, prev_memories, prev_pafs, prev_heatmaps, prev_tafs):
        """Model III: the [L, R] block on (L^{t-1}, V^t, V^{t-1}, R^{t-1}), then psi_K."""
        prev_taf_memory, prev_paf_memory = prev_memories
        paf_branch, taf_branch = self.step.stages[1].paf, self.step.taf.residual
        tafs_start = self.step.paf_channels + 2 * FEATURE_CHANNELS
        pafs = paf_branch.from_shares([paf_branch.share(prev_pafs, 0),
                                       self.paf_share.share(bias=True),
                                       paf_branch.share(prev_tafs, tafs_start), prev_paf_memory])
        tafs = self.step.taf(pafs, [taf_branch.share(prev_pafs, 0),
                                    self.taf_current.share(bias=True),
                                    taf_branch.share(prev_tafs, tafs_start), prev_taf_memory])
        return pafs, self.heatmaps(pafs, prev_heatmaps), tafs


def corrupt_state(pafs, heatmaps, tracks, rng):
    """One of the ways a state can lose people: zeroed, blurred, shifted or a person erased."""
    kind = ("zeroed", "blurred", "shifted", "erased")[int(rng.integers(4))]
    if kind == "zeroed":
        return torch.zeros_like(pafs), torch.zeros_like(heatmaps), kind
    if kind == "blurred":
        blur = lambda x: F.avg_pool2d(x, 5, 1, 2, count_include_pad=False)
        return blur(pafs), blur(heatmaps), kind
    if kind == "shifted":
        shift = tuple(int(s) for s in rng.integers(-3, 4, size=2))
        return torch.roll(pafs, shift, (2, 3)), torch.roll(heatmaps, shift, (2, 3)), kind
    mask = torch.ones(1, 1, *pafs.shape[2:])
    present = [person for person in tracks if (person[:, 2] > 0).any()]
    if present:
        person = present[int(rng.integers(len(present)))]
        erased = np.ones(pafs.shape[2:], np.float32)
        box_mask(erased, [person], 2)
        mask = torch.from_numpy(erased)[None, None]
    return pafs * mask, heatmaps * mask, kind


def field_loss(pafs, heatmaps, window, t, foreground_weight):
    """L2 of frame t's PAFs and heatmaps to the teacher's, each grid cell weighted 1 plus
    `foreground_weight` times the teacher's strongest keypoint or PAF response there."""
    target_pafs, target_heatmaps = window.pafs[t:t + 1], window.heatmaps[t:t + 1]
    if not foreground_weight:
        return F.mse_loss(pafs, target_pafs) + F.mse_loss(heatmaps, target_heatmaps)
    response = torch.maximum(target_heatmaps[:, :-1].amax(1, keepdim=True),
                             target_pafs.abs().amax(1, keepdim=True)).clamp(0, 1)
    weight = 1 + foreground_weight * response
    return ((pafs - target_pafs) ** 2 * weight).mean() \
        + ((heatmaps - target_heatmaps) ** 2 * weight).mean()


def spatial_loss(step, window, first_iterations, recovery_probability, bptt_length, rng,
                 foreground_weight=0.0):
    """Phase 1: L2 of every recurrent-stage output to the teacher's PAFs and heatmaps
    (`field_loss`), averaged over outputs. The first frame runs `first_iterations` times (Image
    Mode); each later frame once, on the previous frame's output, corrupted at one random frame
    with the given probability."""
    corrupted_at = -1
    if len(window.features) > 1 and rng.random() < recovery_probability:
        corrupted_at = int(rng.integers(1, len(window.features)))
    total, outputs = torch.zeros(()), 0
    for t in range(len(window.features)):
        frame = StudentFrames(step, window.features[t:t + 1])
        if t == 0:
            pafs, heatmaps = frame.first_frame_fields()
        if t == corrupted_at:
            pafs, heatmaps, _ = corrupt_state(pafs, heatmaps, window.tracks[t - 1], rng)
        if t > 0 and t % bptt_length == 0:
            pafs, heatmaps = pafs.detach(), heatmaps.detach()
        for _ in range(first_iterations if t == 0 else 1):
            pafs, heatmaps = frame.recurrent(pafs, heatmaps)
            total = total + field_loss(pafs, heatmaps, window, t, foreground_weight)
            outputs += 1
    return total / outputs


def taf_loss(step, window, first_iterations, taf_width, bptt_length):
    """Phase 2: L2 of the TAFs to the rendered targets under their mask, on the (locked)
    student's own fields, unrolled from a first frame as the exported step runs."""
    targets = window.taf_targets(step.links, taf_width)
    total = torch.zeros(())
    for t in range(len(window.features)):
        frame = StudentFrames(step, window.features[t:t + 1])
        with torch.no_grad():
            if t == 0:
                prev_pafs, prev_heatmaps = frame.first_frame_fields()
                for _ in range(first_iterations - 1):
                    prev_pafs, prev_heatmaps = frame.recurrent(prev_pafs, prev_heatmaps)
                prev_memory = frame.taf_memory()
                prev_tafs = torch.zeros(1, step.taf_channels, *window.features.shape[2:])
            pafs, heatmaps = frame.recurrent(prev_pafs, prev_heatmaps)
        if t > 0 and t % bptt_length == 0:
            prev_tafs = prev_tafs.detach()
        tafs = frame.tafs(prev_memory, prev_pafs, pafs, prev_tafs)
        mask = window.taf_mask[t:t + 1]
        total = total + F.mse_loss(tafs * mask, targets[t:t + 1] * mask)
        prev_pafs, prev_heatmaps, prev_tafs = pafs, heatmaps, tafs
        with torch.no_grad():
            prev_memory = frame.taf_memory()
    return total / len(window.features)


def joint_losses(step, window, taf_width, recovery_probability, bptt_length, rng,
                 foreground_weight=0.0):
    """Model III, whose PAFs and TAFs come from one block: the mean field loss and the mean TAF
    loss (under its mask) of every frame, unrolled from a first frame as the exported step
    runs, with the same truncation and corruption as `spatial_loss`."""
    targets = window.taf_targets(step.links, taf_width)
    corrupted_at = -1
    if len(window.features) > 1 and rng.random() < recovery_probability:
        corrupted_at = int(rng.integers(1, len(window.features)))
    fields, tafs_loss = torch.zeros(()), torch.zeros(())
    for t in range(len(window.features)):
        frame = StudentFrames(step, window.features[t:t + 1])
        current_memories = frame.memories()
        if t == 0:  # a first frame's features stand in for the previous frame's
            pafs, heatmaps = frame.first_frame_fields()
            tafs = torch.zeros(1, step.taf_channels, *window.features.shape[2:])
            memories = current_memories
        if t == corrupted_at:
            pafs, heatmaps, _ = corrupt_state(pafs, heatmaps, window.tracks[t - 1], rng)
        if t > 0 and t % bptt_length == 0:
            pafs, heatmaps, tafs = pafs.detach(), heatmaps.detach(), tafs.detach()
            memories = [memory.detach() for memory in memories]
        pafs, heatmaps, tafs = frame.fields_and_tafs(memories, pafs, heatmaps, tafs)
        memories = current_memories
        mask = window.taf_mask[t:t + 1]
        fields = fields + field_loss(pafs, heatmaps, window, t, foreground_weight)
        tafs_loss = tafs_loss + F.mse_loss(tafs * mask, targets[t:t + 1] * mask)
    return fields / len(window.features), tafs_loss / len(window.features)


# -- training -------------------------------------------------------------------------------

def freeze_all_but(step, modules):
    """Only `modules` train, less the first-layer depthwise filters that read features."""
    for parameter in step.parameters():
        parameter.requires_grad = False
    parameters = []
    for module in modules:
        for name, parameter in module.named_parameters():
            if "layers.0.depthwise" not in name:
                parameter.requires_grad = True
                parameters.append(parameter)
    return parameters


def optimise(parameters, steps, loss_of_step, config, log, name, evaluate=None):
    """Adam with the rate halved at 50 % and 80 % of the steps; a log line every 5 %."""
    optimiser = torch.optim.Adam(parameters, lr=config.learning_rate, betas=config.betas,
                                 weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.MultiStepLR(
        optimiser, [int(steps * 0.5), int(steps * 0.8)], gamma=0.5)
    history, started, every = [], time.perf_counter(), max(steps // 20, 1)
    for iteration in range(steps):
        loss = loss_of_step(iteration)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        history.append({"step": iteration + 1, "loss": loss.item()})
        if (iteration + 1) % every == 0 or iteration == 0:
            recent = float(np.mean([h["loss"] for h in history[-every:]]))
            line = f"{name} step {iteration + 1}/{steps}  training loss {recent:.6f}"
            if evaluate is not None and (iteration + 1) % (every * 4) == 0:
                history[-1]["held_out"] = evaluate()
                line += f"  held-out {history[-1]['held_out']}"
            log(line + f"  ({time.perf_counter() - started:.0f} s)")
    return history


def final_loss(history):
    """The mean training loss of the last 5 % of the steps."""
    return round(float(np.mean([h["loss"] for h in history[-max(len(history) // 20, 1):]])), 6)


def train(step, footage, config, log=print, held_out=()):
    """Two phases, each with its loss history; `held_out` windows are scored along the way.

    Model II, as in the paper: first the recurrent stage, then with it locked the TAF block on
    the stage's own fields. Model III, whose PAFs and TAFs come from one block that the paper
    keeps unlocked throughout: first that block and the heatmap branch on both losses, then the
    TAF block alone, still on both (its TAFs feed the next frame's PAFs)."""
    if step.model_type not in ("II", "III"):
        raise ValueError(f"this trainer trains Models II and III, not Model {step.model_type}")
    # Zero-initialised residual branches start with tiny gradients; denormal floats would slow
    # every CPU convolution of the backward pass many times over.
    torch.set_flush_denormal(True)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    step.image_mode_iterations = config.image_mode_iterations
    evaluate = (lambda: held_out_losses(step, held_out, config)) if held_out else None

    def video_window():
        source = footage[int(rng.integers(len(footage)))]
        return sample_window(source, config.sequence_length, config, rng)

    def spatial_step(_):
        if rng.random() < config.image_mode_share:
            window = sample_window(footage[int(rng.integers(len(footage)))], 1, config, rng)
            return spatial_loss(step, window, config.image_mode_training_iterations, 0,
                                config.bptt_length, rng, config.foreground_weight)
        return spatial_loss(step, video_window(), config.image_mode_iterations,
                            config.recovery_probability, config.bptt_length, rng,
                            config.foreground_weight)

    def taf_step(_):
        return taf_loss(step, video_window(), step.image_mode_iterations, config.taf_width,
                        config.bptt_length)

    def joint_step(_):
        return sum(joint_losses(step, video_window(), config.taf_width,
                                config.recovery_probability, config.bptt_length, rng,
                                config.foreground_weight))

    if step.model_type == "II":
        phases = [("spatial", "recurrent stage", [step.stages[1]], config.spatial_steps,
                   spatial_step),
                  ("taf", "TAF block", [step.taf], config.taf_steps, taf_step)]
    else:
        phases = [("spatial", "[L, R] block and heatmaps", [step.stages[1], step.taf],
                   config.spatial_steps, joint_step),
                  ("taf", "TAF block", [step.taf], config.taf_steps, joint_step)]
    step.train()
    history = {}
    for phase, name, modules, steps, loss_of_step in phases:
        if steps:
            history[phase] = optimise(freeze_all_but(step, modules), steps, loss_of_step,
                                      config, log, name, evaluate)
    step.eval()
    return history


def held_out_footage(folders, labeller):
    """The held-out clips, labelled, for the losses only (never trained on)."""
    footage = []
    for name, scale, start, frames in HELD_OUT:
        try:
            path = find_file(folders, name)
        except FileNotFoundError:
            continue
        footage.append(label_frames(f"{name} x{scale}", read_video(path, scale, start, frames),
                                    labeller))
    return footage


def held_out_losses(step, held_out, config, windows_per_clip=6):
    """Mean spatial loss (the card's Image Mode, no corruption) and TAF loss, over the same
    windows of the held-out footage every time; and both over each held-out clip
    whole, every frame on the whole grid from its first frame on, where the state has run as
    long as it runs in use (windows of a few frames do not show a state that drifts later)."""
    rng = np.random.default_rng(config.seed + 1)
    windows = [sample_window(footage, config.sequence_length, config, rng)
               for footage in held_out for _ in range(windows_per_clip)]
    clips = [make_window(footage, list(range(len(footage.features))),
                         (0, 0, *footage.features.shape[2:]), config) for footage in held_out]

    def losses(window):
        if step.model_type == "III":
            return joint_losses(step, window, config.taf_width, 0, config.bptt_length, rng)
        return (spatial_loss(step, window, step.image_mode_iterations, 0, config.bptt_length,
                             rng),
                taf_loss(step, window, step.image_mode_iterations, config.taf_width,
                         config.bptt_length))

    mean = lambda values: round(float(np.mean([value.item() for value in values])), 6)
    with torch.no_grad():
        (fields, tafs), (clip_fields, clip_tafs) = [zip(*map(losses, group))
                                                    for group in (windows, clips)]
    return {"fields": mean(fields), "tafs": mean(tafs), "fields_whole_clips": mean(clip_fields),
            "tafs_whole_clips": mean(clip_tafs)}


ARRAYS = ("features", "pafs", "heatmaps")


def save_footage(folder, labelling, footage, held_out):
    """The labelled footage as one .npy file per array (loaded memory-mapped, so that several
    training runs share one copy) and the rest in a pickle."""
    folder.mkdir(exist_ok=True)
    records = []
    for index, item in enumerate(footage + held_out):
        for name in ARRAYS:
            np.save(folder / f"{index}-{name}.npy", getattr(item, name))
        records.append({f.name: getattr(item, f.name) for f in fields(item)
                        if f.name not in ARRAYS})
    with (folder / "footage.pkl").open("wb") as file:
        pickle.dump({"labelling": labelling, "records": records, "training": len(footage)}, file)


def load_footage(folder):
    """(labelling, training footage, held-out footage) as save_footage left them, or None."""
    if not (folder / "footage.pkl").is_file():
        return None
    with (folder / "footage.pkl").open("rb") as file:
        saved = pickle.load(file)
    footage = [Footage(**record, **{name: np.load(folder / f"{index}-{name}.npy", mmap_mode="r")
                                    for name in ARRAYS})
               for index, record in enumerate(saved["records"])]
    return saved["labelling"], footage[:saved["training"]], footage[saved["training"]:]


def describe(config):
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}
