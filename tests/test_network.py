"""The PyTorch network against the original TF graph, and its ONNX export against PyTorch."""

import json

import cv2
import numpy as np
import onnx
import onnxruntime as ort
import pytest
from click.testing import CliRunner

torch = pytest.importorskip("torch")

from conftest import EXPORTED_TOPOLOGY, REFERENCE, SHARED_DATA, randomised  # noqa: E402
from staf_cli.export import main as staf_export  # noqa: E402
from staf_deploy.skeletons import SKELETONS, TOPOLOGIES, taf_links  # noqa: E402
from staf_export.export import (CARD_KEY, average_of_graphs, build_step,  # noqa: E402
                                export_step, model_card, step_from_graph)
from staf_export.network import FEATURE_CHANNELS, MODEL_TYPES  # noqa: E402

pytestmark = pytest.mark.slow

CASES = ["astronaut_432x368", "basketball1_656x368", "vtest400_656x496", "messi5_320x200"]


@pytest.fixture(scope="module")
def real_frames():
    capture = cv2.VideoCapture(str(SHARED_DATA / "vtest.avi"))
    frames = []
    for _ in range(5):
        ok, frame = capture.read()
        assert ok
        frames.append(cv2.resize(frame, (248, 184), interpolation=cv2.INTER_AREA))
    return frames


@pytest.mark.parametrize("case", CASES)
def test_imported_network_reproduces_the_original_graph(model_one, case):
    reference = np.load(REFERENCE / "tfpose_mobilenet_thin_outputs.npz")
    image = torch.from_numpy(reference[f"{case}_input"]).to(torch.uint8)
    height, width = image.shape[1] // 8, image.shape[2] // 8
    with torch.no_grad():
        heatmaps, pafs, *_ = model_one(image, *model_one.zero_state(height, width))
    ours = torch.cat([heatmaps, pafs], dim=1).permute(0, 2, 3, 1).numpy()
    assert ours.shape == reference[f"{case}_output"].shape
    assert np.abs(ours - reference[f"{case}_output"]).max() <= 1e-3


def test_topology_b_warm_start_copies_each_limbs_paf(model_one):
    image = torch.zeros(1, 64, 64, 3, dtype=torch.uint8)
    image[:, 20:40, 10:50] = 200
    with torch.no_grad():
        _, pafs, tafs, *_ = model_one(image, *model_one.zero_state(8, 8))
    skeleton = model_one.skeleton
    for index, (a, b) in enumerate(model_one.links):
        limb = skeleton["limbs"].index([a, b]) if [a, b] in skeleton["limbs"] else \
            skeleton["limbs"].index([b, a])
        sign = 1 if [a, b] in skeleton["limbs"] else -1
        cx, cy = skeleton["paf_channels"][limb]
        assert torch.allclose(tafs[0, 2 * index], sign * pafs[0, cx])
        assert torch.allclose(tafs[0, 2 * index + 1], sign * pafs[0, cy])


@pytest.mark.parametrize("model_type", MODEL_TYPES)
@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_every_model_and_topology_has_the_cards_fields_and_state(model_type, topology):
    """What the export of each of the nine writes and runs, short of exporting it (the test
    below exports one of each model type, each topology once): the card's links, fields and
    state, and the step's fields and next state in the card's channels and order."""
    step = build_step(model_type, topology)
    card = model_card(step)
    assert card["taf_links"] == taf_links(SKELETONS["COCO-18"], topology)
    assert card["model_type"] == model_type and card["topology"] == topology
    state = step.zero_state(8, 10)
    with torch.no_grad():
        heatmaps, pafs, tafs, *next_state = step(torch.zeros(1, 64, 80, 3, dtype=torch.uint8),
                                                 *state)
    assert heatmaps.shape[1] == card["outputs"]["heatmaps"][1] == \
        len(SKELETONS["COCO-18"]["keypoints"]) + 1
    assert pafs.shape[1] == card["outputs"]["pafs"][1] == 2 * len(SKELETONS["COCO-18"]["limbs"])
    assert tafs.shape[1] == card["outputs"]["tafs"][1] == 2 * len(card["taf_links"])
    assert len(card["state"]) == len(state) == len(next_state)
    for spec, before, after in zip(card["state"], state, next_state):
        assert spec["output"] == "next_" + spec["input"]
        assert before.shape == after.shape and list(after.shape[:2]) == spec["shape"][:2]
    assert card["state"][-1]["input"] == "state_started" and next_state[-1][0] == 1.0


@pytest.mark.parametrize("model_type", MODEL_TYPES)
def test_exported_step_matches_pytorch_over_a_real_sequence(exported_step, real_frames,
                                                             model_type):
    step, path = exported_step(model_type)
    topology = EXPORTED_TOPOLOGY[model_type]
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    card = json.loads(session.get_modelmeta().custom_metadata_map[CARD_KEY])

    inputs = [i.name for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    state_inputs = [s["input"] for s in card["state"]]
    assert inputs == ["image"] + state_inputs
    assert outputs == ["heatmaps", "pafs", "tafs"] + [s["output"] for s in card["state"]]
    assert card["taf_links"] == taf_links(SKELETONS["COCO-18"], topology)
    assert card["model_type"] == model_type and card["topology"] == topology

    grid = (real_frames[0].shape[0] // 8, real_frames[0].shape[1] // 8)
    torch_state = step.zero_state(*grid)
    onnx_state = [s.numpy() for s in torch_state]
    for frame in real_frames:
        ours = session.run(None, {"image": frame[None], **dict(zip(state_inputs, onnx_state))})
        with torch.no_grad():
            theirs = step(torch.from_numpy(frame[None]), *torch_state)
        for name, a, b in zip(outputs, ours, theirs):
            assert a.shape == tuple(b.shape), name
            assert np.abs(a - b.numpy()).max() <= 1e-4, name
        assert ours[0].shape[1] == len(SKELETONS["COCO-18"]["keypoints"]) + 1
        assert ours[2].shape[1] == 2 * len(card["taf_links"])
        onnx_state, torch_state = ours[3:], list(theirs[3:])
    assert onnx_state[-1][0] == 1.0  # the step marks the state as started
    if model_type != "I":  # stage 1 (20 convolutions) runs on first frames only
        graph = onnx.load(str(path)).graph
        (choose,) = [n for n in graph.node if n.op_type == "If"]
        then_branch = next(a.g for a in choose.attribute if a.name == "then_branch")
        assert sum(n.op_type == "Conv" for n in then_branch.node) == 20


def test_a_deep_first_frame_runs_model_ones_stages_on_first_frames_only(tmp_path, model_one,
                                                                       real_frames, paf_weights):
    """Model II with first_frame_depth 5 and pretrained stage 6 as its recurrent stage: a first
    frame's PAFs are Model I's (stage 6's PAF branch on stages 1-5); later frames run the
    recurrent stage alone, as a depth-1 graph does."""
    deep = build_step("II", "B", graph_path=paf_weights, recurrent_stage=6, first_frame_depth=5)
    shallow = build_step("II", "B", graph_path=paf_weights, recurrent_stage=6)
    grid = (real_frames[0].shape[0] // 8, real_frames[0].shape[1] // 8)
    paths = [export_step(step, tmp_path / f"{name}.onnx", model_card(step), 184, 248)
             for name, step in (("deep", deep), ("shallow", shallow))]
    card = json.loads({p.key: p.value for p in onnx.load(paths[0]).metadata_props}[CARD_KEY])
    assert card["first_frame_depth"] == 5 and card["recurrent_stage"] == 6
    assert "stages 1 to 5" in card["first_frame"]
    session = ort.InferenceSession(str(paths[0]), providers=["CPUExecutionProvider"])
    state = [s.numpy() for s in deep.zero_state(*grid)]
    names = [i.name for i in session.get_inputs()[1:]]
    torch_state = deep.zero_state(*grid)
    for number, frame in enumerate(real_frames[:3]):
        image = torch.from_numpy(frame[None])
        ours = session.run(None, {"image": frame[None], **dict(zip(names, state))})
        with torch.no_grad():
            theirs = deep(image, *torch_state)
            if number == 0:
                _, model_one_pafs, *_ = model_one(image, *model_one.zero_state(*grid))
                assert np.abs(ours[1] - model_one_pafs.numpy()).max() <= 1e-4
        assert all(np.abs(a - b.numpy()).max() <= 1e-4 for a, b in zip(ours, theirs))
        state, torch_state = ours[3:], list(theirs[3:])
    graphs = [onnx.load(str(path)).graph for path in paths]
    later = [sum(n.op_type == "Conv" for n in graph.node) for graph in graphs]
    assert later[0] == later[1]
    first = [sum(n.op_type == "Conv" for a in graph.node for b in a.attribute if b.name ==
                 "then_branch" for n in b.g.node) for graph in graphs]
    assert first == [20 * 5, 20]  # stage 1 alone, or stages 1 to 5: 20 convolutions each
    loaded, _ = step_from_graph(paths[0])
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(),
                                                 deep.state_dict().values()))
    with pytest.raises(ValueError, match="must come before the recurrent stage 3"):
        build_step("II", "B", recurrent_stage=3, first_frame_depth=3)


def concatenated_step(step, features, previous):
    """One step as the paper writes it: every block on the concatenation of its inputs, the
    previous frame's features V^{t-1} kept whole. previous: None on a first frame, else
    (features, pafs, heatmaps, tafs) of the previous frame."""
    if step.model_type == "I":
        pafs, heatmaps = step.multi_stage(features)
        prev_features, prev_pafs, _, prev_tafs = previous or (features, pafs, None,
                                                              torch.zeros_like(pafs[:, :1])
                                                              .expand(-1, step.taf_channels,
                                                                      -1, -1))
        tafs = step.taf.warm_start(pafs) + step.taf.residual(
            torch.cat([prev_features, features, prev_pafs, pafs, prev_tafs], 1))
        return pafs, heatmaps, tafs
    stage = step.stages[0]
    prev_features, prev_pafs, prev_heatmaps, prev_tafs = previous or (
        features, stage.paf(features), stage.heatmap(features),
        torch.zeros(1, step.taf_channels, *features.shape[2:]))
    if step.model_type == "II":
        pafs, heatmaps = step.recurrent(features, prev_pafs, prev_heatmaps)
        block_input = torch.cat([prev_features, features, prev_pafs, pafs, prev_tafs], 1)
    else:
        block_input = torch.cat([prev_pafs, features, prev_features, prev_tafs], 1)
        pafs = step.stages[1].paf(block_input)
        heatmaps = step.stages[1].heatmap(torch.cat([pafs, prev_heatmaps, features], 1))
    return pafs, heatmaps, step.taf.warm_start(pafs) + step.taf.residual(block_input)


@pytest.mark.parametrize("model_type", MODEL_TYPES)
def test_the_state_memory_gives_the_fields_of_the_concatenated_blocks(model_type):
    """The state carries V^{t-1} as its share of each block's first layer; the fields must be
    those of the blocks run on the whole V^{t-1}, frame after frame."""
    step = randomised(build_step(model_type, "B")).eval()
    generator = torch.Generator().manual_seed(1)
    frames = [torch.rand(1, FEATURE_CHANNELS, 6, 7, generator=generator) for _ in range(4)]
    state, previous = step.zero_state(6, 7), None
    assert sum(step.state_channels().values()) < FEATURE_CHANNELS / 3
    with torch.no_grad():
        for features in frames:
            heatmaps, pafs, tafs, *state = step.step_from_features(features, *state)
            expected = concatenated_step(step, features, previous)
            for name, ours, theirs in zip(("pafs", "heatmaps", "tafs"), (pafs, heatmaps, tafs),
                                          expected):
                assert torch.allclose(ours, theirs, atol=1e-4, rtol=1e-4), name
            previous = (features, pafs, heatmaps, tafs)
    assert tafs.abs().max() > 0.1  # the residual took part


def test_staf_export_averages_the_weights_of_several_graphs(tmp_path, exported_step):
    first, first_path = exported_step("II")
    second = randomised(build_step("II", "B"), seed=2)
    card = dict(model_card(second, training={"status": "run 1"}),
                measured={"engines": {"rows": [{"provider": "cpu", "precision": "fp32"}]}})
    second_path = export_step(second, tmp_path / "run1.onnx", card)
    result = CliRunner().invoke(staf_export, ["--from-model", str(first_path), "--from-model",
                                              str(second_path), "-o", str(tmp_path / "mean.onnx")])
    assert result.exit_code == 0, result.output
    mean, card = step_from_graph(tmp_path / "mean.onnx")
    weights = [step.state_dict() for step in (first, second)]
    for name, value in mean.state_dict().items():
        assert torch.allclose(value, (weights[0][name] + weights[1][name]) / 2, atol=1e-7), name
    assert [run["training"]["status"] for run in card["training"]["averaged"]] == ["run 0",
                                                                                    "run 1"]
    assert "measured" not in card

    other = exported_step("III")[1]  # another model type and topology
    result = CliRunner().invoke(staf_export, ["--from-model", str(first_path), "--from-model",
                                              str(other), "-o", str(tmp_path / "bad.onnx")])
    assert result.exit_code == 1 and "differs" in result.output and "topology" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "bad.onnx").exists()
    loaded = step_from_graph(first_path)
    with pytest.raises(ValueError, match="differs from b.onnx in its topology$"):
        average_of_graphs(["b.onnx", "a.onnx"], [loaded, (loaded[0], dict(loaded[1],
                                                                          topology="A"))])


@pytest.mark.parametrize("model_type", MODEL_TYPES)
def test_a_graphs_weights_load_back_into_the_step(exported_step, model_type):
    """staf-export --from-model rebuilds the step from a graph's weights, including the biases
    the exporter drops (all zero) or shares (equal values)."""
    step, path = exported_step(model_type)
    loaded, card = step_from_graph(path)
    assert card["model_type"] == model_type and card["state"] == model_card(step)["state"]
    ours, theirs = loaded.state_dict(), step.state_dict()
    assert ours.keys() == theirs.keys()
    for name in ours:
        assert torch.equal(ours[name], theirs[name]), name



def test_staf_paf_weights_stands_in_only_for_a_missing_weights_option(tmp_path, monkeypatch,
                                                                      paf_weights):
    notes = tmp_path / "notes.onnx"
    notes.write_text("not a model")
    monkeypatch.setenv("STAF_PAF_WEIGHTS", str(paf_weights))
    result = CliRunner().invoke(staf_export, ["--from-model", str(notes), "-o",
                                              str(tmp_path / "out.onnx")])
    assert result.exit_code == 1 and "not a STAF step graph" in result.output, result.output
    result = CliRunner().invoke(staf_export, ["--weights", str(paf_weights), "--from-model",
                                              str(notes), "-o", str(tmp_path / "out.onnx")])
    assert result.exit_code == 1 and "not both" in result.output, result.output
    monkeypatch.setenv("STAF_PAF_WEIGHTS", str(tmp_path / "missing.pb"))
    result = CliRunner().invoke(staf_export, ["-o", str(tmp_path / "out.onnx")])
    assert result.exit_code == 1 and "missing.pb: no such file" in result.output, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.onnx"]


def test_staf_export_builds_a_model_two_with_keyframes(tmp_path, paf_weights):
    """--recurrent-stage, --first-frame-depth and --keyframe-every reach the graph's card;
    --from-model keeps a graph's keyframes or sets new ones; misuses are one-line errors."""
    def export(*arguments):
        return CliRunner().invoke(staf_export, [str(a) for a in arguments])

    def card_of(path):
        return json.loads({p.key: p.value for p in onnx.load(path).metadata_props}[CARD_KEY])

    built = tmp_path / "keyframes.onnx"
    result = export("--model", "II", "--weights", paf_weights, "--recurrent-stage", 6,
                    "--first-frame-depth", 5, "--keyframe-every", 6, "-o", built)
    assert result.exit_code == 0, result.output
    card = card_of(built)
    assert (card["recurrent_stage"], card["first_frame_depth"], card["keyframe_every"]) == (6, 5, 6)
    assert "stages 1 to 5" in card["first_frame"] and "Every 6 steps" in card["first_frame"]
    again = tmp_path / "again.onnx"
    result = export("--from-model", built, "--keyframe-every", 3, "-o", again)
    assert result.exit_code == 0, result.output
    card = card_of(again)
    assert (card["first_frame_depth"], card["keyframe_every"]) == (5, 3)
    assert "Every 3 steps" in card["first_frame"] and card["first_frame"].count("keyframe") == 1
    for arguments, words in [
            (["--model", "I", "--weights", paf_weights, "--keyframe-every", 4],
             "Models II and III"),
            (["--model", "I", "--weights", paf_weights, "--recurrent-stage", 4],
             "Models II and III"),
            (["--from-model", built, "--first-frame-depth", 2], "keeps its own"),
            (["--model", "II", "--weights", paf_weights, "--recurrent-stage", 3,
              "--first-frame-depth", 3], "must come before the recurrent stage 3")]:
        result = export(*arguments, "-o", tmp_path / "bad.onnx")
        assert result.exit_code == 1 and words in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.onnx", "keyframes.onnx"]
