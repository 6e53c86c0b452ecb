"""Model I trained end to end on labelled stills: COCO's human labels, then the teacher's pseudo-
labels (image_labels.py).

Each step draws a batch of augmented crops and takes the L2 of every one of the six stages' PAFs
and heatmaps against the drawn targets (OpenPose's intermediate supervision), each grid cell
weighted by the crop's loss weights, so that people nobody labelled are not taught as
background. The stages train first; after `backbone_after` of the steps the backbone joins at
its own, lower rate. Two guards against forgetting what the pretrained network knows: L2-SP, the
squared distance of the weights to the pretrained ones, and distillation, the L2 of the last
stage's fields to the pretrained network's own on the same crop. The caller's `evaluate` scores
the model on held-out images before training and `evaluations` times along it; the best weights by its "select" figure are kept (early stopping on held-out AP,
not on the training loss).
"""

import copy
import time
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .image_labels import Augmentation, training_sample


@dataclass
class ImageTrainingConfig:
    seed: int = 0
    steps: int = 1200
    batch: int = 4
    learning_rate: float = 5e-5  # the stages', Adam, halved at 50 % and 80 % of the steps
    backbone_rate: float = 5e-6  # 0: the backbone stays frozen
    backbone_after: float = 0.25  # of the steps: the stages alone, before the backbone joins
    l2_sp: float = 0.0  # weight of sum((w - w_pretrained)^2)
    distillation: float = 0.0  # weight of the last stage's L2 to the pretrained fields
    teacher_share: float = 0.0  # of the samples: photos labelled by the teacher alone
    calibrated_targets: bool = False  # draw targets at the pretrained network's own scale
    evaluations: int = 4  # evenly spaced over the steps, the last at the end
    augmentation: Augmentation = field(default_factory=Augmentation)

    def describe(self):
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def read_image(path):
    image = cv2.imread(str(path))
    if image is None:
        raise ValueError(f"cannot read image {path}")
    return image


class Samples:
    """Batches of augmented crops from human-labelled images and, for `teacher_share` of the
    samples, from teacher-labelled ones; decoded images are kept in memory."""

    def __init__(self, human, teacher, config):
        self.human, self.teacher, self.config = human, teacher, config
        self.images = {}
        self.rng = np.random.default_rng(config.seed)

    def image(self, labelled):
        if labelled.path not in self.images:
            self.images[labelled.path] = read_image(labelled.path)
        return self.images[labelled.path]

    def batch(self):
        crops, targets, weights = [], [], []
        for _ in range(self.config.batch):
            pool = self.teacher if self.teacher and \
                self.rng.random() < self.config.teacher_share else self.human
            labelled = pool[int(self.rng.integers(len(pool)))]
            crop, target, weight = training_sample(self.image(labelled), labelled, self.rng,
                                                   self.config.augmentation)
            crops.append(crop)
            targets.append(target)
            weights.append(weight)
        as_tensor = lambda arrays: torch.from_numpy(np.stack(arrays))
        image = as_tensor(crops).permute(0, 3, 1, 2).float().contiguous()
        return image, as_tensor(targets), as_tensor(weights)[:, None]


def stage_outputs(step, features):
    """Every stage's (PAFs, heatmaps), first to last."""
    outputs, stage_input = [], features
    for stage in step.stages:
        pafs, heatmaps = stage.paf(stage_input), stage.heatmap(stage_input)
        outputs.append((pafs, heatmaps))
        stage_input = torch.cat([pafs, heatmaps, features], dim=1)
    return outputs


def labels_loss(outputs, targets, weights, paf_channels):
    """Sum over stages of the weighted L2 to the drawn targets."""
    pafs_target, heatmaps_target = targets[:, :paf_channels], targets[:, paf_channels:]
    error = lambda output, target: ((output - target) ** 2 * weights).mean()
    return sum(error(pafs, pafs_target) + error(heatmaps, heatmaps_target)
               for pafs, heatmaps in outputs)


class Guards:
    """What keeps the trained network near the pretrained one."""

    def __init__(self, step, config):
        self.config = config
        if config.distillation:
            self.pretrained = copy.deepcopy(step).eval()
            for parameter in self.pretrained.parameters():
                parameter.requires_grad = False
        if config.l2_sp:
            self.anchors = {name: parameter.detach().clone()
                            for name, parameter in step.named_parameters()}

    def loss(self, step, image, outputs):
        total = torch.zeros(())
        if self.config.l2_sp:
            total = total + self.config.l2_sp * sum(
                ((parameter - self.anchors[name]) ** 2).sum()
                for name, parameter in step.named_parameters() if parameter.requires_grad)
        if self.config.distillation:
            with torch.no_grad():
                pafs, heatmaps = self.pretrained.multi_stage(self.pretrained.backbone(image))
            last_pafs, last_heatmaps = outputs[-1]
            total = total + self.config.distillation * (
                F.mse_loss(last_pafs, pafs) + F.mse_loss(last_heatmaps, heatmaps))
        return total


def fitted_target_scales(step, samples, crops=48):
    """(PAF scale, heatmap scale): the least-squares factors that bring targets drawn as
    OpenPose draws them to the network's own outputs on `crops` training crops (the
    pretrained network's peaks are about half as high as such targets)."""
    dots, squares = np.zeros(2), np.zeros(2)
    with torch.no_grad():
        for _ in range(-(-crops // samples.config.batch)):
            image, targets, weights = samples.batch()
            pafs, heatmaps = step.multi_stage(step.backbone(image))
            parts = [(pafs, targets[:, :step.paf_channels]),
                     (heatmaps[:, :-1], targets[:, step.paf_channels:-1])]
            for n, (output, target) in enumerate(parts):
                dots[n] += float((output * target * weights).sum())
                squares[n] += float((target * target * weights).sum())
    return tuple(float(x) for x in np.round(dots / squares, 3))


def train_on_images(step, samples, config, evaluate=None, log=print, keep="best"):
    """Train Model I's stages, then its backbone too; the history (losses, held-out figures)
    and the best evaluation. With keep "best", the step is left with the best weights by
    evaluate's "select" figure; with "last" (or without evaluation), with the last ones."""
    if step.model_type != "I":
        raise ValueError(f"this trainer trains Model I, not Model {step.model_type}")
    torch.set_flush_denormal(True)
    torch.manual_seed(config.seed)
    if config.calibrated_targets:
        scales = fitted_target_scales(step, samples)
        config.augmentation.paf_scale, config.augmentation.heatmap_scale = scales
        log(f"targets drawn at the network's scale: PAFs x{scales[0]}, heatmaps x{scales[1]}")
    guards = Guards(step, config)
    stages = [p for p in step.stages.parameters()]
    backbone = [p for p in step.backbone.parameters()]
    for parameter in step.parameters():
        parameter.requires_grad = False
    for parameter in stages:
        parameter.requires_grad = True
    groups = [{"params": stages, "lr": config.learning_rate}]
    if config.backbone_rate:
        groups.append({"params": backbone, "lr": 0.0})
    optimiser = torch.optim.Adam(groups)
    milestones = [int(config.steps * 0.5), int(config.steps * 0.8)]
    history, started = [], time.perf_counter()
    best = {"figures": evaluate(step) if evaluate else None, "step": 0,
            "weights": copy.deepcopy(step.state_dict())}
    if best["figures"] is not None:
        log(f"step 0: {best['figures']}")
    every = max(config.steps // 40, 1)
    backbone_from = int(config.backbone_after * config.steps)
    evaluate_at = {round(config.steps * (k + 1) / config.evaluations)
                   for k in range(config.evaluations)}
    for iteration in range(1, config.steps + 1):
        factor = 0.5 ** sum(iteration > m for m in milestones)
        optimiser.param_groups[0]["lr"] = config.learning_rate * factor
        if config.backbone_rate and iteration > backbone_from:
            for parameter in backbone:
                parameter.requires_grad = True
            optimiser.param_groups[1]["lr"] = config.backbone_rate * factor
        step.train()
        image, targets, weights = samples.batch()
        outputs = stage_outputs(step, step.backbone(image))
        loss = labels_loss(outputs, targets, weights, step.paf_channels)
        guard = guards.loss(step, image, outputs)
        optimiser.zero_grad()
        (loss + guard).backward()
        optimiser.step()
        history.append({"step": iteration, "loss": loss.item(), "guard": guard.item()})
        if iteration % every == 0 or iteration == 1:
            recent = history[-every:]
            log(f"step {iteration}/{config.steps}  labels loss "
                f"{np.mean([h['loss'] for h in recent]):.6f}  guard "
                f"{np.mean([h['guard'] for h in recent]):.6f}  "
                f"({time.perf_counter() - started:.0f} s)")
        if evaluate and iteration in evaluate_at:
            step.eval()
            figures = evaluate(step)
            history[-1]["held_out"] = figures
            log(f"step {iteration}: {figures}")
            if figures["select"] > best["figures"]["select"]:
                best = {"figures": figures, "step": iteration,
                        "weights": copy.deepcopy(step.state_dict())}
    if evaluate and keep == "best":
        step.load_state_dict(best["weights"])
    step.eval()
    for parameter in step.parameters():
        parameter.requires_grad = False
    return history, {"step": best["step"], "figures": best["figures"]}
