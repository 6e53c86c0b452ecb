"""Video Mode training of the temporal half: TAF blocks, Model II's recurrent stage, Model III.

No registry carries human keypoint annotations, so labels come from the product itself: Model I
(the pretrained six-stage PAF network) labels real footage. Its six-stage heatmaps and PAFs are
the distillation targets for the spatial outputs, and its decoded poses, with identities, give
the TAF targets rendered with the paper's Omega.

Sequences of T frames come in two kinds:
- real consecutive frames of a video, 1 to 4 frames apart (skip-frame augmentation), identities
  from conservative frame-to-frame matching; a person without a sure match is masked out;
- the paper's Video Mode augmentation: one frame moved along a smooth random similarity
  transform (scale 0.7-1.3, rotation -20..30 degrees, translation up to 50 px), whose labels
  move with it, so identities are exact.

The backbone is frozen, so its features are computed once per frame and cached in memory.
"""

import math
import time
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from staf_deploy.field_rendering import render_tafs
from staf_deploy.poses import Decoder, DecoderOptions
from .network import STRIDE


@dataclass
class TrainingConfig:
    model_type: str = "II"
    topology: str = "B"
    steps: int = 600
    sequence_length: int = 4
    learning_rate: float = 1e-4  # the paper's Video Mode rate is 4e-5 over 300k steps; ours are few
    betas: tuple = (0.9, 0.999)
    weight_decay: float = 5e-4
    seed: int = 0
    real_sequences: int = 160  # per video
    synthetic_sequences: int = 8  # per still or video frame chosen for augmentation
    max_skip: int = 3
    taf_width: float = 1.0  # grid cells: the PAF's half-width at stride 8
    label_threshold: float = 0.2  # keypoint confidence a label needs
    label_min_keypoints: int = 6
    match_distance: float = 1.5  # grid cells: mean keypoint distance of a sure match
    mask_margin: int = 2  # grid cells around an unsure person left out of the TAF loss
    scale_range: tuple = (0.7, 1.3)
    rotation_range: tuple = (-20.0, 30.0)
    max_translation: float = 50.0


@dataclass
class Clip:
    """One training sequence at grid resolution (float16 to halve the cache)."""
    source: str
    features: np.ndarray  # (T, 864, h, w)
    pafs: np.ndarray  # (T, 2*limbs, h, w) Model I's stage-6 PAFs: the target
    heatmaps: np.ndarray  # (T, K+1, h, w) Model I's stage-6 heatmaps: the target
    tracks: np.ndarray  # (T, N, K, 3) labelled poses, person n the same in every frame
    taf_mask: np.ndarray  # (T, 1, h, w) 0 where a label is unsure
    rendered: dict = field(default_factory=dict, repr=False)  # TAF targets by topology

    def taf_targets(self, links, width):
        """(T, 2*links, h, w): the paper's Omega from each person at t-1 to itself at t (the
        first frame links each person to itself: no motion)."""
        key = (tuple(map(tuple, links)), width)
        if key not in self.rendered:
            grid = self.features.shape[2:]
            self.rendered[key] = np.stack([
                render_tafs(self.tracks[max(t - 1, 0)], self.tracks[t], links, grid, width)
                for t in range(len(self.tracks))])
        return self.rendered[key]


@dataclass
class Labeller:
    """Model I's spatial stages: features, six-stage fields and decoded poses of a frame."""
    model_one: torch.nn.Module
    config: TrainingConfig
    options: DecoderOptions = field(default_factory=DecoderOptions)

    def __post_init__(self):
        self.decoder = Decoder(self.model_one.skeleton, STRIDE, self.options)

    @torch.no_grad()
    def __call__(self, frame_bgr):
        image = torch.from_numpy(np.ascontiguousarray(frame_bgr[None]))
        features = self.model_one.backbone(image.permute(0, 3, 1, 2).float().contiguous())
        pafs, heatmaps = self.model_one.multi_stage(features)
        heatmaps_np, pafs_np = heatmaps[0].numpy(), pafs[0].numpy()
        keypoints, _ = self.decoder(heatmaps_np, pafs_np)
        return features[0].numpy(), pafs_np, heatmaps_np, keypoints

    def sure_poses(self, keypoints):
        """Keypoints confident enough to be labels, people with enough of them; and the rest."""
        poses = keypoints.copy()
        poses[poses[..., 2] < self.config.label_threshold] = 0
        sure = (poses[..., 2] > 0).sum(axis=1) >= self.config.label_min_keypoints
        return poses[sure], keypoints[~sure]


def pad_to_stride(frame):
    height, width = frame.shape[:2]
    padded = np.zeros((-(-height // STRIDE) * STRIDE, -(-width // STRIDE) * STRIDE, 3), np.uint8)
    padded[:height, :width] = frame
    return padded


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


def box_mask(mask, people, margin):
    for person in people:
        found = person[person[:, 2] > 0]
        if len(found) == 0:
            continue
        x0, y0 = np.floor(found[:, :2].min(axis=0)).astype(int) - margin
        x1, y1 = np.ceil(found[:, :2].max(axis=0)).astype(int) + margin
        mask[max(y0, 0):max(y1 + 1, 0), max(x0, 0):max(x1 + 1, 0)] = 0


def make_clip(source, labelled, tracks, unsure, config):
    """labelled: per frame (features, pafs, heatmaps); tracks: per frame (N, K, 3) poses with
    person n the same in every frame (zeros where absent); unsure: per frame people to mask."""
    grid = labelled[0][0].shape[1:]
    masks = []
    for people in unsure:
        mask = np.ones(grid, np.float32)
        box_mask(mask, people, config.mask_margin)
        masks.append(mask[None])
    stack = lambda index: np.stack([frame[index] for frame in labelled]).astype(np.float16)
    return Clip(source, stack(0), stack(1), stack(2), np.stack(tracks),
                np.stack(masks).astype(np.float16))


def real_clip(source, frames, labeller, config):
    """Consecutive video frames; identities by conservative matching, the rest masked."""
    labelled, sure, unsure = [], [], []
    for frame in frames:
        features, pafs, heatmaps, keypoints = labeller(pad_to_stride(frame))
        labelled.append((features, pafs, heatmaps))
        good, bad = labeller.sure_poses(keypoints)
        sure.append(good)
        unsure.append(list(bad))
    num_keypoints = sure[0].shape[1] if len(sure[0]) else len(labeller.model_one.skeleton["keypoints"])
    # Chain identities through the sequence; people without a sure match are masked.
    chains = [[i] for i in range(len(sure[0]))]
    for t in range(1, len(frames)):
        matches = match_people(sure[t - 1], sure[t], config.match_distance)
        by_previous = {j: i for i, j in matches.items()}
        kept = []
        for chain in chains:
            if chain[-1] in by_previous:
                kept.append(chain + [by_previous[chain[-1]]])
            else:
                unsure[t - 1].append(sure[t - 1][chain[-1]])
        chained = {chain[-1] for chain in kept}
        unsure[t] += [sure[t][i] for i in range(len(sure[t])) if i not in chained]
        chains = kept
    tracks = [np.zeros((len(chains), num_keypoints, 3), np.float32) for _ in frames]
    for n, chain in enumerate(chains):
        for t, index in enumerate(chain):
            tracks[t][n] = sure[t][index]
    return make_clip(source, labelled, tracks, unsure, config)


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
    moved = poses.copy()
    pixels = (poses[..., :2] + 0.5) * STRIDE - 0.5
    pixels = pixels @ matrix[:, :2].T + matrix[:, 2]
    moved[..., :2] = (pixels + 0.5) / STRIDE - 0.5
    inside = (moved[..., 0] >= 0) & (moved[..., 0] <= grid[1] - 1) & \
             (moved[..., 1] >= 0) & (moved[..., 1] <= grid[0] - 1)
    moved[~inside | (poses[..., 2] <= 0)] = 0
    return moved


def synthetic_clip(source, image, labeller, config, rng):
    """The paper's Video Mode augmentation of one frame: exact identities."""
    image = pad_to_stride(image)
    _, _, _, keypoints = labeller(image)
    sure, unsure = labeller.sure_poses(keypoints)
    grid = (image.shape[0] // STRIDE, image.shape[1] // STRIDE)
    labelled, tracks, masked = [], [], []
    for matrix in similarity_path(rng, config.sequence_length, image.shape[:2], config):
        frame = cv2.warpAffine(image, matrix, (image.shape[1], image.shape[0]),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        features, pafs, heatmaps, _ = labeller(frame)
        labelled.append((features, pafs, heatmaps))
        tracks.append(move_poses(sure, matrix, grid))
        masked.append([move_poses(p[None], matrix, grid)[0] for p in unsure])
    return make_clip(source, labelled, tracks, masked, config)


def clip_windows(video_frames, length, max_skip, count, rng, crop):
    """`count` random cropped windows of `length` frames, 1 + skip apart (skip 0..max_skip)."""
    windows = []
    for _ in range(count):
        step = 1 + int(rng.integers(0, max_skip + 1))
        start = int(rng.integers(0, len(video_frames) - step * (length - 1)))
        frames = video_frames[start:start + step * length:step]
        windows.append((f"frames {start}:{start + step * length}:{step}",
                        crop_sequence(frames, crop, rng)))
    return windows


def crop_sequence(frames, size, rng):
    """The same random (height, width) window of every frame."""
    height, width = frames[0].shape[:2]
    crop_h, crop_w = min(size[0], height), min(size[1], width)
    y = int(rng.integers(0, height - crop_h + 1))
    x = int(rng.integers(0, width - crop_w + 1))
    return [frame[y:y + crop_h, x:x + crop_w] for frame in frames]


# Training footage: (file in the data folder, scale, crop). cam02.mp4 is held out.
TRAINING_VIDEOS = [("vtest.avi", 1.0, (256, 320)), ("cam01.mp4", 0.25, (288, 272))]
TRAINING_STILLS = [("basketball1.png", 0.8), ("basketball2.png", 0.8), ("messi5.jpg", 1.0),
                   ("astronaut.png", 0.6), ("grace_hopper.jpg", 0.5), ("person.jpg", 0.8),
                   ("kite.jpg", 0.4)]
HELD_OUT = ["cam02.mp4"]


def read_video(path, scale):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames
        if scale != 1.0:
            frame = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        frames.append(frame)


def build_dataset(data_dir, labeller, config, log=print):
    """Real and synthetic training clips from the training footage, labelled by Model I."""
    rng = np.random.default_rng(config.seed)
    clips, started = [], time.perf_counter()
    for name, scale, crop in TRAINING_VIDEOS:
        frames = read_video(data_dir / name, scale)
        for where, window in clip_windows(frames, config.sequence_length, config.max_skip,
                                          config.real_sequences, rng, crop):
            clips.append(real_clip(f"{name} {where}", window, labeller, config))
        for _ in range(config.synthetic_sequences * 4):
            index = int(rng.integers(len(frames)))
            image = crop_sequence([frames[index]], crop, rng)[0]
            clips.append(synthetic_clip(f"{name} frame {index} moved", image, labeller, config,
                                        rng))
        log(f"{name}: {len(clips)} clips so far ({time.perf_counter() - started:.0f} s)")
    for name, scale in TRAINING_STILLS:
        image = cv2.imread(str(data_dir / name))
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        for _ in range(config.synthetic_sequences):
            clips.append(synthetic_clip(f"{name} moved", image, labeller, config, rng))
    log(f"{len(clips)} clips of {config.sequence_length} frames "
        f"({time.perf_counter() - started:.0f} s)")
    return clips


# -- training -------------------------------------------------------------------------------

def trainable_parameters(step):
    """Model I: the TAF block only. II: the recurrent stage and the TAF block. III: the [L,R]
    block (its PAF branch and the TAF block) and the heatmap branch. The backbone and the
    first-frame stage stay frozen."""
    if step.model_type == "I":
        modules = [step.taf]
    else:
        modules = [step.stages[1], step.taf]
    for parameter in step.parameters():
        parameter.requires_grad = False
    parameters = [p for module in modules for p in module.parameters()]
    for parameter in parameters:
        parameter.requires_grad = True
    return parameters


def clip_loss(step, clip, taf_width):
    """Unrolled over the clip from a zero state: L2 to Model I's PAFs and heatmaps (Models II,
    III) and to the rendered TAFs under their mask, averaged over frames."""
    tensor = lambda array: torch.from_numpy(array.astype(np.float32))
    features, pafs, heatmaps = tensor(clip.features), tensor(clip.pafs), tensor(clip.heatmaps)
    tafs, mask = tensor(clip.taf_targets(step.links, taf_width)), tensor(clip.taf_mask)
    state = step.zero_state(*features.shape[2:])
    losses = {name: torch.zeros(()) for name in ("pafs", "heatmaps", "tafs")}
    for t in range(len(features)):
        out = step.step_from_features(features[t:t + 1], *state)
        if step.model_type != "I":
            losses["heatmaps"] = losses["heatmaps"] + F.mse_loss(out[0], heatmaps[t:t + 1])
            losses["pafs"] = losses["pafs"] + F.mse_loss(out[1], pafs[t:t + 1])
        losses["tafs"] = losses["tafs"] + F.mse_loss(out[2] * mask[t:t + 1],
                                                     tafs[t:t + 1] * mask[t:t + 1])
        state = list(out[3:])
    return {name: value / len(features) for name, value in losses.items()}


def train(step, clips, config, log=print):
    # Zero-initialised residual branches start with tiny gradients; denormal floats would slow
    # every CPU convolution of the backward pass many times over.
    torch.set_flush_denormal(True)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    parameters = trainable_parameters(step)
    optimiser = torch.optim.Adam(parameters, lr=config.learning_rate, betas=config.betas,
                                 weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.MultiStepLR(
        optimiser, [int(config.steps * 0.5), int(config.steps * 0.8)], gamma=0.5)
    step.train()
    history, started = [], time.perf_counter()
    for iteration in range(config.steps):
        clip = clips[int(rng.integers(len(clips)))]
        losses = clip_loss(step, clip, config.taf_width)
        total = sum(losses.values())
        optimiser.zero_grad()
        total.backward()
        optimiser.step()
        schedule.step()
        history.append({k: v.item() for k, v in losses.items()})
        if (iteration + 1) % max(config.steps // 20, 1) == 0 or iteration == 0:
            recent = history[-max(config.steps // 20, 1):]
            mean = {k: float(np.mean([h[k] for h in recent])) for k in recent[0]}
            log(f"step {iteration + 1}/{config.steps}  " + "  ".join(
                f"{k} {v:.5f}" for k, v in mean.items()) +
                f"  ({time.perf_counter() - started:.0f} s)")
    step.eval()
    return history


def mean_losses(step, clips, taf_width):
    with torch.no_grad():
        losses = [clip_loss(step, clip, taf_width) for clip in clips]
    return {k: round(float(np.mean([l[k].item() for l in losses])), 6) for k in losses[0]}


def describe(config):
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}
