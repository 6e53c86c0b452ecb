"""Human-labelled images to validate on, never to train on, and pooled OKS AP over them.

Two sets: `labelled/`, mmpose's small human-labelled test sets of eight sources (see
shared/data/MANIFEST.md), and the held-out split of `train/coco/` (image_labels.coco_split).
`python -m bench labelled` scores the shipped models on the first; training early-stops on
both. No PyTorch here, so that the benchmarks read it too (`TorchStills` takes a torch step but
imports nothing of torch).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

SETS = {
    "coco": "coco/test_coco.json",
    "ochuman": "ochuman/test_ochuman.json",
    "crowdpose": "crowdpose/test_crowdpose.json",
    "posetrack18": "posetrack18/annotations/test_posetrack18_val.json",
    "aic": "aic/test_aic.json",
    "mhp": "mhp/test_mhp.json",
    "exlpose": "exlpose/test_exlpose.json",
    "jhmdb": "jhmdb/test_jhmdb_sub1.json",
}


@dataclass
class Labelled:
    """Images (ids unique over the sets) and COCO-17 ground truth."""
    images: list  # dicts: id, file_name, width, height, ignore_regions, path, set
    annotations: list

    def subset(self, name):
        images = [image for image in self.images if image["set"] == name]
        ids = {image["id"] for image in images}
        return images, [a for a in self.annotations if a["image_id"] in ids]


def load_labelled(folder):
    """Every set of labelled/ (SETS), read in place."""
    from staf_deploy.evaluation import coco

    images, annotations = [], []
    for number, (name, relative) in enumerate(SETS.items()):
        set_images, set_annotations, _ = coco.read_ground_truth(Path(folder) / relative)
        unique = {image["id"]: 1000 * (number + 1) + i for i, image in enumerate(set_images)}
        images += [image | {"id": unique[image["id"]], "set": name,
                            "path": Path(folder) / name / image["file_name"]}
                   for image in set_images]
        annotations += [a | {"image_id": unique[a["image_id"]]} for a in set_annotations]
    for number, annotation in enumerate(annotations):
        annotation["id"] = number + 1
    return Labelled(images, annotations)


def load_coco_held_out(folder):
    """The held-out split of train/coco/ (every eighth image by id), never trained on."""
    return _load_coco_part(folder, held_out=True)


def load_coco_training(folder):
    """The training split of train/coco/: the rest."""
    return _load_coco_part(folder, held_out=False)


def _load_coco_part(folder, held_out):
    from staf_deploy.evaluation import coco

    from .image_labels import coco_split, read_coco

    images, _ = read_coco(folder)
    part = "coco-held-out" if held_out else "coco-training"
    kept = {image["id"] for image in coco_split(images)[1 if held_out else 0]}
    all_images, annotations, _ = coco.read_ground_truth(Path(folder) / "person_keypoints.json")
    return Labelled([image | {"set": part, "path": Path(folder) / image["file_name"]}
                     for image in all_images if image["id"] in kept],
                    [a for a in annotations if a["image_id"] in kept])


def coco_results(image_id, keypoints, scores):
    """COCO keypoint results: one per person."""
    return [{"image_id": image_id, "keypoints": np.asarray(k).ravel().tolist(),
             "score": float(s)} for k, s in zip(keypoints, scores)]


def pooled_ap(detector, labelled):
    """Pooled OKS AP (pycocotools) of a detector (`detect(bgr) -> (COCO-17 keypoints,
    scores)`) over a Labelled set."""
    import cv2

    from staf_deploy.evaluation import coco

    results = []
    for image in labelled.images:
        keypoints, scores = detector.detect(cv2.imread(str(image["path"])))
        results += coco_results(image["id"], keypoints, scores)
    return coco.evaluate(labelled.images, labelled.annotations, results)["AP"]


class TorchStills:
    """A Model I step in PyTorch on stills, as staf-track runs its graph on a photo: the frame
    resized to `height` and padded to the stride, the runtime's decoder, keypoints mapped back
    to the frame and to COCO-17."""

    def __init__(self, step, height=368):
        from staf_deploy.card import Skeleton
        from staf_deploy.coco import slots_of
        from staf_deploy.poses import Decoder, DecoderOptions

        from .network import STRIDE

        self.step, self.height, self.stride = step, height, STRIDE
        skeleton = Skeleton.from_dict(step.skeleton)
        self.decoder = Decoder(skeleton, STRIDE, DecoderOptions())
        self.slots = slots_of(skeleton.keypoints)

    def detect(self, frame):
        import torch

        from staf_deploy.coco import to_coco17
        from staf_deploy.step import Fields, network_image

        image, scale, _ = network_image(frame, self.height, self.stride)
        with torch.no_grad():
            tensor = torch.from_numpy(image).permute(0, 3, 1, 2).float().contiguous()
            pafs, heatmaps = self.step.multi_stage(self.step.backbone(tensor))
        fields = Fields(heatmaps[0].numpy(), pafs[0].numpy(), None, self.stride / scale)
        poses = self.decoder(fields.heatmaps, fields.pafs)
        return to_coco17(fields.to_source(poses.keypoints, frame.shape), self.slots), \
            poses.scores
