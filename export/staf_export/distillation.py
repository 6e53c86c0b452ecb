"""Model I trained toward its own test-time augmentation: one pass that gives what `--flip` (and
`--multi-scale`) give in two (or six).

The teacher is a Model I step graph run as `staf-track` runs it (`NetworkStep`: fp32 on the
CPU provider, with flip and optionally multi-scale averaging). The student starts from the same
weights. Frames come from the training videos and stills, resized to the student's input height
as the runtime resizes them. Each frame's backbone features are computed once, and only the CPM
stages train, all six or the last few (the backbone and each branch's first depthwise filters
over the features stay as they were), so a step runs no backbone. The loss is the L2 of every
stage's heatmaps and PAFs against the teacher's final fields, or against its decoded poses
drawn as ground truth (OpenPose's intermediate supervision), over whole frames: on a crop, the
stages would see zero padding where the teacher saw more of the frame (a scratch run's first
32 x 40-cell crops had about 6 times a whole frame's loss). Model I's TAF block is the PAF warm
start with a zero residual, so its TAFs follow the new PAFs as they are.
"""

import time
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from staf_deploy.card import Skeleton
from staf_deploy.poses import Decoder
from staf_deploy.step import NetworkStep, network_image
from .field_rendering import render_heatmaps, render_pafs
from .network import STRIDE
from .footage import MORE_SCENES, TRAINING_STILLS
from .training import box_mask, find_file, freeze_all_but, optimise, resample_fields, sure_poses

DISTILLATION_VIDEOS = ("vtest.avi", "cam01.mp4") + tuple(name for name, *_ in MORE_SCENES)
DISTILLATION_HELD_OUT = ("cam02.mp4",)


@dataclass
class DistillationConfig:
    seed: int = 0
    flip: bool = True  # the teacher averages each frame with its mirror image
    multi_scale: bool = False  # ... and over heights 2x, 1x and 0.5x the student's
    height: int = 368  # the student's (and the runtime's default) input height
    frames_per_video: int = 25  # evenly spaced over each video
    steps: int = 1200
    # Adam's, halved at 50 % and 80 % of the steps. In a trial on two frames, 1e-4 raised the
    # loss above the pretrained one at first; 1e-5 and 3e-5 lowered it.
    learning_rate: float = 2e-5
    betas: tuple = (0.9, 0.999)
    weight_decay: float = 0.0
    batch: int = 2  # whole frames a step
    trained_stages: int = 6  # the last this many of the six CPM stages train
    # "fields": the teacher's averaged fields. "poses": its decoded poses, drawn the way ground
    # truth is drawn (Gaussians of `sigma` cells, PAFs `paf_width` cells either side of a limb),
    # with the cells around people too unsure to be labels left out of the loss.
    targets: str = "fields"
    sigma: float = 1.0
    paf_width: float = 1.0
    label_threshold: float = 0.2  # keypoint confidence a drawn keypoint needs
    label_min_keypoints: int = 6  # drawn keypoints a labelled person needs
    unsure_margin: int = 2  # cells around an unsure person's keypoints left out

    def __post_init__(self):
        if self.targets not in ("fields", "poses"):
            raise ValueError(f"targets {self.targets!r}: expected 'fields' or 'poses'")

    def labelling(self):
        """What decides the labels (a cache of them is valid for these)."""
        keys = ("flip", "multi_scale", "height", "frames_per_video")
        return {**{key: getattr(self, key) for key in keys},
                "videos": list(DISTILLATION_VIDEOS), "stills": [s[0] for s in TRAINING_STILLS],
                "held_out": list(DISTILLATION_HELD_OUT)}

    def describe(self):
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass
class Labels:
    """Per frame: the student's backbone features and the teacher's PAFs and heatmaps
    concatenated (in that order), both on the student's grid, float16; and where given, the
    (h, w) weight of each cell in the loss."""
    features: list
    targets: list
    masks: list = None

    def __len__(self):
        return len(self.features)


def drawn_as_ground_truth(labels, step, config):
    """The labels with the teacher's decoded poses, drawn the way ground truth is drawn, as
    targets (config.targets "poses")."""
    skeleton = Skeleton.from_dict(step.skeleton)
    decoder = Decoder(skeleton, STRIDE)
    targets, masks = [], []
    for target in labels.targets:
        pafs, heatmaps = (np.asarray(part, np.float32) for part in
                          (target[:step.paf_channels], target[step.paf_channels:]))
        keypoints, _ = decoder(heatmaps, pafs)
        sure, unsure = sure_poses(keypoints, config.label_threshold, config.label_min_keypoints)
        grid = heatmaps.shape[1:]
        drawn = np.concatenate([
            render_pafs(sure, skeleton.limbs, grid, config.paf_width, skeleton.paf_channels),
            render_heatmaps(sure, grid, config.sigma)])
        mask = np.ones(grid, np.float32)
        box_mask(mask, unsure, config.unsure_margin)
        targets.append(drawn.astype(np.float16))
        masks.append(mask)
    return Labels(labels.features, targets, masks)


def evenly_spaced_frames(path, count):
    capture = cv2.VideoCapture(str(path))
    total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    wanted = set(np.linspace(0, max(total - 1, 0), count).round().astype(int).tolist())
    frames, index = [], 0
    while len(frames) < len(wanted):
        ok, frame = capture.read()
        if not ok:
            break
        if index in wanted:
            frames.append(frame)
        index += 1
    return frames


def distillation_frames(folders, config, videos=DISTILLATION_VIDEOS, stills=TRAINING_STILLS):
    frames = []
    for name in videos:
        frames += evenly_spaced_frames(find_file(folders, name), config.frames_per_video)
    frames += [cv2.imread(str(find_file(folders, name))) for name, _ in stills]
    return frames


class Teacher:
    """The teacher's fields and the student's features for one frame, on the student's grid."""

    def __init__(self, teacher_graph, student, config):
        self.network = NetworkStep(teacher_graph, provider="cpu", precision="fp32",
                                   height=config.height, multi_scale=config.multi_scale,
                                   flip=config.flip)
        self.student, self.height = student, config.height

    @torch.no_grad()
    def __call__(self, frame_bgr):
        image, _, _ = network_image(frame_bgr, self.height, STRIDE)
        features = self.student.backbone(
            torch.from_numpy(image).permute(0, 3, 1, 2).float().contiguous())[0]
        self.network.reset()
        # The teacher resizes the frame itself, as the runtime does. Its fields are on its first
        # height's grid: the student's, or twice it with multi-scale.
        fields = self.network(frame_bgr)
        target = np.concatenate([fields.pafs, fields.heatmaps])
        grid = tuple(features.shape[1:])
        if target.shape[1:] != grid:
            target = resample_fields(np.ascontiguousarray(target), grid)
        return features.numpy().astype(np.float16), target.astype(np.float16)


def label(frames, teacher, log=print):
    labels, started = Labels([], []), time.perf_counter()
    for number, frame in enumerate(frames, start=1):
        features, target = teacher(frame)
        labels.features.append(features)
        labels.targets.append(target)
        if number % 50 == 0 or number == len(frames):
            log(f"labelled {number}/{len(frames)} frames ({time.perf_counter() - started:.0f} s)")
    return labels


def stage_losses(step, features, targets, mask=None):
    """Sum over the six stages of the L2 of their PAFs and heatmaps against the targets, each
    cell weighted by `mask` (1, 1, h, w) where given."""
    pafs_target, heatmaps_target = targets[:, :step.paf_channels], targets[:, step.paf_channels:]
    error = (lambda output, target: F.mse_loss(output.float(), target)) if mask is None else \
        (lambda output, target: ((output.float() - target) ** 2 * mask).mean())
    loss, stage_input = 0.0, features
    for stage in step.stages:
        pafs, heatmaps = stage.paf(stage_input), stage.heatmap(stage_input)
        loss = loss + error(pafs, pafs_target) + error(heatmaps, heatmaps_target)
        stage_input = torch.cat([pafs, heatmaps, features], dim=1)
    return loss


def frame_loss(step, labels, index):
    as_tensor = lambda array: torch.from_numpy(array[None].astype(np.float32))
    mask = None if labels.masks is None else as_tensor(labels.masks[index][None])
    return stage_losses(step, as_tensor(labels.features[index]), as_tensor(labels.targets[index]),
                        mask)


def bf16_autocast():
    """bfloat16 autocast where the CPU computes it natively (AVX512-BF16 or AMX): about 1.5x
    faster steps here; plain float32 elsewhere, where emulated bfloat16 would be slower."""
    native = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=native)


def held_out_loss(step, labels):
    with torch.no_grad(), bf16_autocast():
        losses = [frame_loss(step, labels, index).item() for index in range(len(labels))]
    return round(float(np.mean(losses)), 6)


def distil(step, labels, config, log=print, held_out=None):
    """Train the last config.trained_stages of Model I's six stages toward the labels; the loss
    history (with held-out losses)."""
    if step.model_type != "I":
        raise ValueError(f"distillation trains Model I, not Model {step.model_type}")
    torch.set_flush_denormal(True)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    evaluate = (lambda: held_out_loss(step, held_out)) if held_out else None

    def loss_of_step(_):
        with bf16_autocast():
            return sum(frame_loss(step, labels, index)
                       for index in rng.integers(len(labels), size=config.batch)) / config.batch

    step.train()
    first = len(step.stages) - config.trained_stages
    name = f"stage {first + 1}" if first + 1 == len(step.stages) else \
        f"stages {first + 1}-{len(step.stages)}"
    history = optimise(freeze_all_but(step, list(step.stages)[first:]), config.steps,
                       loss_of_step, config, log, name, evaluate)
    step.eval()
    return history
