"""The network step: onnxruntime over any STAF step graph, its recurrent state kept between frames.

The graph's contract (written by `staf-export`, described by the model card in its metadata):
input `image` uint8 [1, H, W, 3] BGR with H, W multiples of the stride; outputs `heatmaps`,
`pafs`, `tafs` at H/stride x W/stride; every `state_X` input has a `next_state_X` output of the
same shape that is fed back on the next frame. All-zero state starts a video (or a new shot).
"""

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .card import (FIELD_NAMES, CardError, ModelCard, check_outputs, check_tensors, grid_sizes,
                   read_card)
from .engines import choose_engine, session_arguments
from .onnx_metadata import NotProtobuf, read_metadata

# The network input has at most the pixels of a height x (MAX_INPUT_ASPECT * height) input:
# a frame 50 times wider than tall must not become a gigabyte input at the requested height.
MAX_INPUT_ASPECT = 3


class ModelError(Exception):
    """The model file cannot be used as a STAF step graph (one line, meant for users)."""


@dataclass
class Fields:
    """One frame's network output at grid resolution, and how grid maps to source pixels."""
    heatmaps: np.ndarray  # (K+1, h, w)
    pafs: np.ndarray  # (2 * limbs, h, w)
    tafs: np.ndarray  # (2 * links, h, w)
    grid_to_source: float  # source pixels per grid cell
    valid: tuple | None = None  # (rows, columns) of the grid that the frame covers (not padding)
    # Where the grid's first cell starts in the source frame (x, y): not (0, 0) for a chip, a
    # network pass over a part of the frame.
    origin: tuple = (0, 0)

    def to_source(self, keypoints, frame_shape):
        """Grid [x, y, c] -> pixels of the source frame (of `frame_shape`); a cell's centre is
        its stride block's centre. Sub-pixel peaks next to the padding can land a fraction past
        the frame's edge: they are clipped to it."""
        out = keypoints.copy()
        found = out[..., 2] > 0
        out[..., :2] = (out[..., :2] + 0.5) * self.grid_to_source - 0.5 + np.asarray(self.origin)
        out[~found] = 0
        np.clip(out[..., 0], 0, frame_shape[1] - 1, out=out[..., 0])
        np.clip(out[..., 1], 0, frame_shape[0] - 1, out=out[..., 1])
        return out


def open_session(path, providers=("CPUExecutionProvider",), options=None, card=None):
    """An onnxruntime session over a STAF step graph, and its ModelCard, checked against the
    graph's tensors; `card` is the card already read from the file's bytes (see read_model_card),
    or None to read it from the session."""
    import onnxruntime as ort

    path = Path(path)
    if path.is_dir():
        raise ModelError(f"{path}: is a directory, not a model file")
    if not path.is_file():
        raise ModelError(f"{path}: no such model file")
    try:
        session = ort.InferenceSession(str(path), options,
                                       providers=list(providers) if providers else None)
    except Exception as error:  # onnxruntime raises several unrelated types for bad files
        raise ModelError(f"{path}: not an ONNX model ({str(error).splitlines()[0][:120]})")
    try:
        if isinstance(card, CardError):
            raise card
        if card is None:
            card = read_card(session.get_modelmeta().custom_metadata_map)
        check_tensors(card, [i.name for i in session.get_inputs()],
                      [o.name for o in session.get_outputs()])
    except CardError as error:
        raise ModelError(f"{path}: {error}") from None
    return session, card


def read_model_card(path):
    """The ModelCard from the file's bytes, to choose the engine before any session exists.
    Where they do not give one, the card's problem (a CardError), or None where the file is no
    protobuf at all: open_session then says what is wrong in one line, after the checks on the
    file itself."""
    try:
        return read_card(read_metadata(path))
    except CardError as error:
        return error
    except (OSError, NotProtobuf, UnicodeDecodeError):
        return None


def open_engine_session(path, engine, threads=0, card=None):
    with session_arguments(engine, threads) as (options, providers):
        return open_session(path, providers, options, card)


def network_input_size(frame_height, frame_width, height, stride):
    """Resize to `height` keeping the aspect ratio, then pad right and bottom to the stride.

    A frame wider than MAX_INPUT_ASPECT:1 is shrunk further, to the pixel count of a
    height x MAX_INPUT_ASPECT * height input.
    """
    scale = height / frame_height
    budget = MAX_INPUT_ASPECT * height * height
    if frame_height * frame_width * scale * scale > budget:
        scale = math.sqrt(budget / (frame_height * frame_width))
    size = (max(1, round(frame_height * scale)), max(1, round(frame_width * scale)))
    padded = (-(-size[0] // stride) * stride, -(-size[1] // stride) * stride)
    return scale, size, padded


def network_image(frame_bgr, height, stride):
    """The step graph's `image` input for a frame: (image (1, H, W, 3) uint8, scale, (h, w) of
    the resized frame inside its padding), as network_input_size sizes it."""
    scale, (h, w), (ph, pw) = network_input_size(*frame_bgr.shape[:2], height, stride)
    image = np.zeros((1, ph, pw, 3), np.uint8)
    image[0, :h, :w] = cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_AREA
                                  if scale < 1 else cv2.INTER_CUBIC)
    return image, scale, (h, w)


class NetworkStep:
    """Runs one STAF step graph frame by frame at one or several input heights.

    Several heights are the paper's multi-scale inference: each scale keeps its own recurrent
    state, and its fields are resized to the first scale's grid and averaged. With flip, every
    height also runs on the mirror image, with its own state, and its fields, mirrored back
    (Mirror), are averaged in too. Where the card sets keyframe_every K, each run's state
    starts afresh on every K-th step: a keyframe, a first frame inside the video. A call may
    name another height than the last one's (the adaptive scale, staf_deploy.scale): the
    recurrent state is then resized to the new grid, as the fields it holds would be.
    """

    def __init__(self, model_path, provider="auto", precision="auto", height=None,
                 multi_scale=False, threads=0, flip=False):
        card = read_model_card(model_path)
        self.engine = choose_engine(card.raw if isinstance(card, ModelCard) else {}, provider,
                                    precision)
        self.model_path = model_path
        self.session, self.card = open_engine_session(model_path, self.engine, threads, card)
        self.device = "cuda" if self.engine.provider == "cuda" else "cpu"
        self.stride = self.card.stride
        self.height = height or self.card.default_height
        # Each run is (share of the height, mirrored); with flip, every height also runs on the
        # mirror image.
        self.runs = [(share, mirrored) for share in ((2, 1, 0.5) if multi_scale else (1,))
                     for mirrored in ((False, True) if flip else (False,))]
        self.mirror = Mirror(self.card)
        self.states = [None] * len(self.runs)
        self.steps_since_start = [0] * len(self.runs)
        self.sizes_run = set()

    def reset(self):
        """Forget the recurrent state: the next frame is a first frame (video start, new shot)."""
        self.states = [None] * len(self.runs)

    def heights(self, height=None):
        """The input heights a frame runs at for a base `height` (None: the step's own), each
        once (a mirrored run is at its plain run's height)."""
        base = height or self.height
        return [int(base * share) for share, mirrored in self.runs if not mirrored]

    def __call__(self, frame_bgr, height=None, fresh=False, flip=None, mirrored_only=False):
        """The frame's Fields at `height` (None: the step's own). `fresh`: a pass of its own,
        from a first frame's state, that leaves the video's state as it was. With fresh,
        `flip`: whether to add the mirror image's runs, whatever the step's own flip;
        `mirrored_only`: the mirror image's runs in place of the plain ones."""
        runs = [(int((height or self.height) * share), mirrored)
                for share, mirrored in self.runs]
        if fresh and (flip is not None or mirrored_only):
            plain = [(h, False) for h, m in runs if not m]
            mirrored = [(h, True) for h, _ in plain]
            runs = mirrored if mirrored_only else plain + (mirrored if flip else [])
        inputs = {}  # a height's network input, shared by its plain and its mirrored run
        for run_height, _ in runs:
            if run_height not in inputs:
                inputs[run_height] = network_image(frame_bgr, run_height, self.stride)
        return average_fields([self._run_scale(None if fresh else i, frame_bgr.shape,
                                               inputs[run_height], run_height, mirrored)
                               for i, (run_height, mirrored) in enumerate(runs)])

    def _run_scale(self, index, frame_shape, network_input, height, mirrored):
        """One run; `index` is the run whose state it takes and keeps, or None: a fresh pass."""
        import onnxruntime as ort

        image, scale, (h, w) = network_input
        if mirrored:
            # The whole padded input is mirrored, so that grid column j mirrors to W - 1 - j.
            image = np.ascontiguousarray(image[:, :, ::-1])
        ph, pw = image.shape[1:3]
        grid = (ph // self.stride, pw // self.stride)
        state = None if index is None else self.states[index]
        first = state is None
        if index == 0 and h < height and (first or state[0].shape()[-2:] != list(grid)):
            warnings.warn(f"a {frame_shape[1]}x{frame_shape[0]} frame is wider than "
                          f"{MAX_INPUT_ASPECT}:1: the network input is {h}x{w}, not {height} "
                          f"high, to cost no more than a {height}x{MAX_INPUT_ASPECT * height} one")
        if first:
            if index is not None:
                self.steps_since_start[index] = 0
            keyframe = False
        else:
            keyframe = self.card.keyframe_every and \
                self.steps_since_start[index] % self.card.keyframe_every == 0
        if first or keyframe:
            state = [ort.OrtValue.ortvalue_from_numpy(zeros, self.device, 0)
                     for zeros in zero_state(self.card, grid)]
        elif state[0].shape()[-2:] != list(grid):
            state = [ort.OrtValue.ortvalue_from_numpy(resized, self.device, 0)
                     for resized in resized_state(self.card, state, grid)]
        if index is not None:
            self.steps_since_start[index] += 1
        if self.engine.provider == "openvino" and image.shape not in self.sizes_run:
            # OpenVINO's first inference at a new input size returns wrong fields for a graph
            # with an If node (Models II and III: heatmap error 0.8 against the CPU provider,
            # exact from the second run on; bench/experiments/bf16_drift.py), so that run is
            # thrown away.
            self.sizes_run.add(image.shape)
            self._run(image, state)
        outputs = self._run(image, state)
        if first:
            try:
                check_outputs(self.card, [value.shape() for value in outputs], grid)
            except CardError as error:
                raise ModelError(f"{self.model_path}: {error}") from None
        if index is not None:
            self.states[index] = outputs[len(FIELD_NAMES):]
        fields = [outputs[i].numpy()[0] for i in range(len(FIELD_NAMES))]
        if mirrored:
            fields = self.mirror(*fields)
        return Fields(*fields, grid_to_source=self.stride / scale,
                      valid=(-(-h // self.stride), -(-w // self.stride)))

    def _run(self, image, state):
        binding = self.session.io_binding()
        binding.bind_cpu_input("image", image)
        for spec, value in zip(self.card.state, state):
            binding.bind_ortvalue_input(spec.input, value)
        for name in FIELD_NAMES:
            binding.bind_output(name, "cpu")
        for spec in self.card.state:
            binding.bind_output(spec.output, self.device)  # stays on the device under CUDA
        try:
            self.session.run_with_iobinding(binding)
        except Exception as error:  # onnxruntime's own error types (out of memory among them)
            where = f"{self.model_path}: the network step at input {image.shape[1]}x{image.shape[2]}"
            wanted = re.search(r"Failed to allocate memory for requested buffer of size (\d+)",
                               str(error))
            if wanted:
                raise ModelError(f"{where} ran out of memory (onnxruntime could not allocate "
                                 f"{int(wanted.group(1)):,} bytes more); try a smaller height"
                                 ) from None
            raise ModelError(f"{where} failed: {str(error).splitlines()[0][:200]}") from None
        return binding.get_outputs()


class Mirror:
    """Fields of the mirror image -> fields of the image: columns reversed, left and right
    keypoints swapped, each limb's and TAF link's vector taken from its mirror partner with x
    negated (and reversed where the partner is stored the other way round)."""

    def __init__(self, card):
        keypoints = card.skeleton.keypoints
        index = {name: i for i, name in enumerate(keypoints)}
        mirrored = [index.get(_mirror_name(name), i) for i, name in enumerate(keypoints)]
        heatmap_channels = card.outputs["heatmaps"][1]
        self.heatmaps = np.array(mirrored + list(range(len(keypoints), heatmap_channels)))
        self.pafs, self.paf_signs = _mirrored_vector_channels(
            card.skeleton.limbs, card.skeleton.paf_channels, mirrored, card.outputs["pafs"][1])
        links = np.asarray(card.taf_links).reshape(-1, 2)
        taf_channels = np.stack([2 * np.arange(len(links)), 2 * np.arange(len(links)) + 1], 1)
        self.tafs, self.taf_signs = _mirrored_vector_channels(
            links, taf_channels, mirrored, card.outputs["tafs"][1])

    def __call__(self, heatmaps, pafs, tafs):
        return [heatmaps[self.heatmaps, :, ::-1],
                pafs[self.pafs, :, ::-1] * self.paf_signs[:, None, None],
                tafs[self.tafs, :, ::-1] * self.taf_signs[:, None, None]]


def _mirror_name(name):
    return re.sub("left|right", lambda m: "right" if m.group() == "left" else "left", name)


def _mirrored_vector_channels(pairs, channels, mirrored, count):
    """For each of `count` vector-field channels, the mirror image's channel it comes from and
    its sign. Pair i = (a, b) has its x, y in channels[i]; its partner is the pair (a', b') of
    the mirrored keypoints (x negated), or (b', a') (y negated)."""
    pairs = np.asarray(pairs).reshape(-1, 2)
    source, sign = np.arange(count), np.ones(count, dtype=np.float32)
    where = {(int(a), int(b)): i for i, (a, b) in enumerate(pairs)}
    for i, (a, b) in enumerate(pairs):
        a, b = mirrored[a], mirrored[b]
        partner, signs = (where[(a, b)], (-1.0, 1.0)) if (a, b) in where else \
            (where[(b, a)], (1.0, -1.0)) if (b, a) in where else (i, (-1.0, 1.0))
        source[channels[i]] = channels[partner]
        sign[channels[i]] = signs
    return source, sign


def zero_state(card, grid):
    """The all-zero state of a first frame, one array per card.state entry, for a grid."""
    sizes = grid_sizes(card, grid)
    return [np.zeros([sizes.get(dim, dim) for dim in spec.shape], dtype=np.float32)
            for spec in card.state]


def average_fields(runs, weights=None, grid=None):
    """The mean of several runs' Fields of one frame (weighted by `weights`, where given) on
    `grid` (source pixels per cell, (rows, columns)), by default the first run's valid part.
    Each run's valid part is resampled bilinearly onto the grid where it lies in the frame
    (runs over chips, parts of the frame, are averaged only where they lie); where the runs
    cover a cell unequally, each counts by its share of it. One run, on its own grid already,
    comes back as it is."""
    first = runs[0]
    grid_to_source, (rows, columns) = grid or (first.grid_to_source, first.valid)
    if len(runs) == 1 and _on_grid(first, grid_to_source, (rows, columns)):
        return first
    weights = np.ones(len(runs)) if weights is None else np.asarray(weights, np.float64)
    totals = [np.zeros((len(f), rows, columns), np.float32)
              for f in (first.heatmaps, first.pafs, first.tafs)]
    coverage = np.zeros((rows, columns), np.float32)
    for weight, run in zip(weights, runs):
        fields = [f[:, :run.valid[0], :run.valid[1]] for f in (run.heatmaps, run.pafs, run.tafs)]
        covered = np.ones(run.valid, np.float32)
        if not _on_grid(run, grid_to_source, (rows, columns)):
            to_run = _grid_to_run(run, grid_to_source)
            fields = [warp_channels(f, to_run, (rows, columns)) for f in fields]
            covered = warp_channels(covered[None], to_run, (rows, columns))[0]
        for total, field in zip(totals, fields):
            total += np.float32(weight) * field
        coverage += np.float32(weight) * covered
    share = 1.0 / np.maximum(coverage, np.float32(1e-6))
    return Fields(*(total * share for total in totals), grid_to_source=grid_to_source,
                  valid=(rows, columns))


def _on_grid(run, grid_to_source, size):
    return run.grid_to_source == grid_to_source and tuple(run.origin) == (0, 0) and \
        tuple(run.valid) == tuple(size)


def _grid_to_run(run, grid_to_source):
    """The affine map (2, 3) from a cell of the frame's grid (grid_to_source) to the run's
    cell at the same source pixel: both map cell c to source (c + 0.5) * g - 0.5 + origin."""
    ratio = grid_to_source / run.grid_to_source
    shift = 0.5 * ratio - 0.5 - np.asarray(run.origin, np.float64) / run.grid_to_source
    return np.array([[ratio, 0.0, shift[0]], [0.0, ratio, shift[1]]], np.float32)


def warp_channels(field, to_source, size):
    """(C, h, w) -> (C, size[0], size[1]): cell (i, j) takes `field` bilinearly at the cell that
    the (2, 3) affine map `to_source` gives for (x=j, y=i); 0 outside it."""
    return _per_channel(field, lambda image: cv2.warpAffine(
        image, to_source, (size[1], size[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT, borderValue=0))


def resized_state(card, state, grid):
    """The recurrent state (OrtValues) on another grid: each tensor's grid dimensions resized
    bilinearly, its other dimensions as they are."""
    resized = []
    for spec, value in zip(card.state, state):
        array = value.numpy()
        if tuple(spec.shape[-2:]) == (f"H/{card.stride}", f"W/{card.stride}"):
            lead = array.shape[:-2]
            flat = array.reshape(-1, *array.shape[-2:])
            array = resize_channels(flat, grid).reshape(*lead, *grid)
        resized.append(np.ascontiguousarray(array, dtype=np.float32))
    return resized


def resize_channels(field, size):
    """(C, h, w) -> (C, size[0], size[1]), bilinear."""
    return _per_channel(field, lambda image: cv2.resize(image, (size[1], size[0]),
                                                        interpolation=cv2.INTER_LINEAR))


def _per_channel(field, operation):
    """An OpenCV image operation on every channel of (C, h, w), 256 channels at a time (its
    limit is 512)."""
    channels_last = np.ascontiguousarray(field.transpose(1, 2, 0))
    done = [operation(channels_last[..., i:i + 256]) for i in range(0, field.shape[0], 256)]
    done = [d[..., None] if d.ndim == 2 else d for d in done]
    return np.concatenate(done, axis=2).transpose(2, 0, 1)
