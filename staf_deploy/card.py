"""The model card: what a STAF step graph says about itself, checked in this one place.

staf-export writes the card as JSON into the ONNX metadata under CARD_KEY. The runtime reads
nothing about a model from anywhere else, so every key it uses is checked here before the first
frame (and the card becomes a ModelCard), and the graph's actual outputs are checked against the
card on the first frame.
"""

import json
from dataclasses import dataclass

import numpy as np

from .scale import ScaleCard

CARD_KEY = "staf_card"
CARD_FORMAT = "staf-step/1"
FIELD_NAMES = ("heatmaps", "pafs", "tafs")
POSETRACK18_SLOTS = 17


class CardError(ValueError):
    """The model card is missing, malformed, or does not match the graph (one line)."""


def _pairs_array(pairs):
    array = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Skeleton:
    """The keypoints a model finds and the limbs its PAFs join them by."""
    keypoints: tuple  # names, in the heatmap channels' order
    limbs: np.ndarray  # (L, 2) int64 keypoint numbers (read-only)
    paf_channels: np.ndarray  # (L, 2) int64: limb l's PAF is in channels paf_channels[l]
    posetrack18_map: tuple  # per PoseTrack 2018 slot, the keypoint number in it, or -1

    @classmethod
    def from_dict(cls, skeleton):
        """From a skeleton dictionary, as a model card and staf_deploy.skeletons hold it."""
        return cls(keypoints=tuple(skeleton["keypoints"]), limbs=_pairs_array(skeleton["limbs"]),
                   paf_channels=_pairs_array(skeleton["paf_channels"]),
                   posetrack18_map=tuple(skeleton["posetrack18_map"]))


@dataclass(frozen=True)
class StateSpec:
    """One recurrent state tensor: fed as `input`, handed back as `output` for the next frame."""
    input: str
    output: str
    shape: tuple  # positive sizes, or "H/<stride>", "W/<stride>" for the grid's


@dataclass(frozen=True, eq=False)
class ModelCard:
    """A checked model card. `raw` is the card as stored, for provenance and for what takes its
    JSON form (the output writers take raw["skeleton"])."""
    name: str
    model_type: str  # "I", "II" or "III"
    topology: str  # the TAF topology, "A", "B" or "C"
    skeleton: Skeleton
    # (T, 2) int64 (keypoint at t-1, keypoint at t) per TAF link, link i in TAF channels 2i, 2i+1
    taf_links: np.ndarray
    stride: int
    default_height: int
    state: tuple  # StateSpec per recurrent state tensor
    outputs: dict  # field name -> [1, channels, "H/<stride>", "W/<stride>"]
    raw: dict
    # Models II and III: the runtime starts the state afresh every this many steps (a keyframe,
    # as at a shot change), so that the recurrent fields cannot drift for long; None: never.
    keyframe_every: int | None = None
    # Where the network is good and the heights it may run at (staf_deploy.scale); None: the
    # card has no `scale` entry, and the model runs at one fixed height.
    scale: ScaleCard | None = None

    @classmethod
    def from_json(cls, text):
        """The card from its JSON text, checked by check_card."""
        return cls.from_dict(parse_card(text))

    @classmethod
    def from_dict(cls, card):
        """From a card already checked by check_card."""
        return cls(name=card["name"], model_type=card["model_type"], topology=card["topology"],
                   skeleton=Skeleton.from_dict(card["skeleton"]),
                   taf_links=_pairs_array(card["taf_links"]), stride=card["stride"],
                   default_height=card["default_height"],
                   state=tuple(StateSpec(spec["input"], spec["output"], tuple(spec["shape"]))
                               for spec in card["state"]),
                   outputs={name: list(card["outputs"][name]) for name in FIELD_NAMES}, raw=card,
                   keyframe_every=card.get("keyframe_every"),
                   scale=ScaleCard.from_dict(card["scale"], card["skeleton"]["keypoints"])
                   if "scale" in card else None)

    @property
    def model_info(self):
        """What the output writers say about the model: its name, type and topology."""
        return {"name": self.name, "type": self.model_type, "topology": self.topology}


def read_card(metadata):
    """The checked ModelCard from an ONNX model's custom metadata map."""
    if CARD_KEY not in metadata:
        raise CardError(f"not a STAF step graph (no '{CARD_KEY}' model card in its metadata; "
                        "make one with staf-export)")
    return ModelCard.from_json(metadata[CARD_KEY])


def check_tensors(card, input_names, output_names):
    """Raise CardError unless the graph has the tensors its ModelCard names."""
    missing = [name for name in ("image",) if name not in input_names]
    missing += [name for name in FIELD_NAMES if name not in output_names]
    missing += [f"{spec.input}->{spec.output}" for spec in card.state
                if spec.input not in input_names or spec.output not in output_names]
    if missing:
        raise CardError(f"not a STAF step graph (missing {', '.join(missing)})")


def parse_card(text):
    """The card's dictionary from its JSON text, checked by check_card."""
    try:
        card = json.loads(text)
    except (ValueError, RecursionError) as error:
        raise CardError(f"its model card is not JSON ({str(error)[:100]})") from None
    if not isinstance(card, dict):
        raise CardError(f"its model card is a JSON {type(card).__name__}, not an object")
    if card.get("format") != CARD_FORMAT:
        raise CardError(f"model card format {card.get('format')!r}, expected {CARD_FORMAT!r}")
    check_card(card)
    return card


def check_card(card):
    """Raise CardError unless `card` has every key the runtime reads, with consistent values."""
    for key in ("name", "model_type", "topology"):
        _expect(isinstance(card.get(key), str), f"'{key}' must be a string")
    stride = card.get("stride")
    _expect(_is_count(stride), "'stride' must be a positive integer")
    _expect(_is_count(card.get("default_height")), "'default_height' must be a positive integer")

    skeleton = _object(card, "skeleton")
    keypoints = _list(skeleton, "keypoints", "skeleton")
    _expect(keypoints and all(isinstance(k, str) for k in keypoints),
            "'skeleton.keypoints' must be a non-empty list of names")
    count = len(keypoints)
    limbs = _pairs(skeleton, "limbs", range(count), "skeleton")
    paf_channels = _pairs(skeleton, "paf_channels", None, "skeleton")
    _expect(len(paf_channels) == len(limbs), "'skeleton.paf_channels' must have one pair per limb")
    posetrack = _list(skeleton, "posetrack18_map", "skeleton")
    _expect(len(posetrack) == POSETRACK18_SLOTS and all(_is_int(k) and -1 <= k < count
                                                        for k in posetrack),
            f"'skeleton.posetrack18_map' must be {POSETRACK18_SLOTS} keypoint numbers or -1")
    taf_links = _pairs(card, "taf_links", range(count))

    grid = (f"H/{stride}", f"W/{stride}")
    outputs = _object(card, "outputs")
    channels = {}
    for name in FIELD_NAMES:
        shape = outputs.get(name)
        _expect(isinstance(shape, list) and len(shape) == 4 and shape[0] == 1
                and _is_count(shape[1]) and tuple(shape[2:]) == grid,
                f"'outputs.{name}' must be [1, channels, \"{grid[0]}\", \"{grid[1]}\"]")
        channels[name] = shape[1]
    _expect(channels["heatmaps"] >= count,
            f"{channels['heatmaps']} heatmap channels for {count} keypoints")
    _expect(all(0 <= c < channels["pafs"] for pair in paf_channels for c in pair),
            f"'skeleton.paf_channels' must lie in the {channels['pafs']} PAF channels")
    _expect(channels["tafs"] == 2 * len(taf_links),
            f"{channels['tafs']} TAF channels for {len(taf_links)} TAF links (2 each)")

    state = _list(card, "state")
    _expect(state, "'state' must list the recurrent state (a STAF step is recurrent)")
    for number, spec in enumerate(state):
        where = f"'state[{number}]'"
        _expect(isinstance(spec, dict), f"{where} must be an object")
        for key in ("input", "output"):
            _expect(isinstance(spec.get(key), str), f"{where}.{key} must be a tensor name")
        shape = spec.get("shape")
        _expect(isinstance(shape, list) and shape and all(_is_count(d) or d in grid for d in shape),
                f"{where}.shape must list positive sizes or \"{grid[0]}\", \"{grid[1]}\"")
        _expect(spec.get("dtype") == "float32", f"{where}.dtype must be \"float32\"")
    for key in ("input", "output"):
        names = [spec[key] for spec in state]
        _expect(len(set(names)) == len(names), f"two 'state' entries share an {key}")

    keyframe_every = card.get("keyframe_every")
    _expect(keyframe_every is None or _is_count(keyframe_every) and keyframe_every >= 2,
            "'keyframe_every' must be an integer of at least 2 (or absent: never)")
    _expect(keyframe_every is None or card["model_type"] != "I",
            "'keyframe_every' is for Models II and III (Model I keeps no fields to refresh)")

    if "scale" in card:
        _check_scale(card["scale"], keypoints, stride)

    # Optional: the engines that passed an accuracy check (staf_deploy.engines reads them).
    measured = card.get("measured", {})
    _expect(isinstance(measured, dict), "'measured' must be an object")
    rows = measured.get("engines", {"rows": []})
    rows = rows.get("rows") if isinstance(rows, dict) else None
    _expect(isinstance(rows, list) and all(
        isinstance(row, dict) and isinstance(row.get("provider"), str)
        and isinstance(row.get("precision"), str)
        and isinstance(row.get("step_ms", 0), (int, float)) for row in rows),
        "'measured.engines.rows' must list objects with a provider and a precision")


def _check_scale(scale, keypoints, stride):
    """The optional `scale` entry (staf_deploy.scale.ScaleCard), written by bench scale_band."""
    _expect(isinstance(scale, dict), "'scale' must be an object")
    limbs = scale.get("size_limbs")
    _expect(isinstance(limbs, list) and limbs and all(
        isinstance(pair, list) and len(pair) == 2 and all(name in keypoints for name in pair)
        for pair in limbs), "'scale.size_limbs' must be pairs of the skeleton's keypoint names")
    shares = scale.get("limb_per_height")
    _expect(isinstance(shares, list) and len(shares) == len(limbs) and all(
        isinstance(v, (int, float)) and v > 0 for v in shares),
        "'scale.limb_per_height' must be a positive number per size limb")
    curve = scale.get("accuracy_by_size")
    _expect(isinstance(curve, list) and len(curve) >= 2 and all(
        isinstance(point, list) and len(point) == 2 and all(isinstance(v, (int, float))
                                                             for v in point)
        and point[0] > 0 and 0 <= point[1] <= 1 for point in curve)
        and all(a[0] < b[0] for a, b in zip(curve, curve[1:])),
        "'scale.accuracy_by_size' must be [size, mean OKS] points, sizes ascending")
    heights = scale.get("heights")
    _expect(isinstance(heights, list) and heights and all(
        _is_count(h) and h % stride == 0 for h in heights),
        f"'scale.heights' must be input heights, multiples of the stride {stride}")


def grid_sizes(card, grid):
    """{"H/<stride>": rows, "W/<stride>": columns}: the card's symbolic sizes on a grid."""
    return {f"H/{card.stride}": grid[0], f"W/{card.stride}": grid[1]}


def check_outputs(card, shapes, grid):
    """Raise CardError unless the shapes the graph gave on a (rows, columns) grid, for the
    fields and then each state output in the card's order, are those the ModelCard promises."""
    sizes = grid_sizes(card, grid)
    promised = [(name, card.outputs[name]) for name in FIELD_NAMES]
    promised += [(spec.output, spec.shape) for spec in card.state]
    for (name, shape), actual in zip(promised, shapes):
        expected, actual = [sizes.get(d, d) for d in shape], list(actual)
        if actual != expected:
            raise CardError(f"its output {name} is {_dims(actual)} where its model card says "
                            f"{_dims(expected)}")


def _dims(shape):
    return "x".join(str(d) for d in shape)


def _expect(condition, problem):
    if not condition:
        raise CardError(f"bad model card: {problem}")


def _object(parent, key):
    value = parent.get(key)
    _expect(isinstance(value, dict), f"'{key}' must be an object")
    return value


def _list(parent, key, within=None):
    value = parent.get(key)
    _expect(isinstance(value, list), f"'{within + '.' if within else ''}{key}' must be a list")
    return value


def _pairs(parent, key, allowed, within=None):
    """A list of [a, b] integer pairs, each in `allowed` (a range) when it is given."""
    pairs = _list(parent, key, within)
    _expect(all(isinstance(p, list) and len(p) == 2 and all(_is_int(v) and v >= 0 and
                                                            (allowed is None or v in allowed)
                                                            for v in p) for p in pairs),
            f"'{within + '.' if within else ''}{key}' must be [a, b] pairs of "
            + (f"keypoint numbers below {len(allowed)}" if allowed is not None else
               "non-negative integers"))
    return pairs


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_count(value):
    return _is_int(value) and value > 0
