"""Provider and precision choice, fallback and refusal; OpenVINO bf16 fields against fp32."""

import platform
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import SAMPLE
from staf_deploy import engines
from staf_deploy.engines import Engine, EngineError, choose_engine
from staf_deploy.step import FIELD_NAMES, NetworkStep
from staf_deploy.video import open_video
from staf_models import MODELS_DIR

MODEL_I = MODELS_DIR / "staf-I-B-coco18.onnx"


def card_with(rows):
    return {"measured": {"engines": {"rows": rows}}}


def row(provider, precision, passed, step_ms):
    return {"provider": provider, "precision": precision, "passed": passed, "step_ms": step_ms}


RECORD = card_with([row("cpu", "fp32", True, 88.0), row("openvino", "fp32", True, 60.0),
                    row("openvino", "fp16", True, 45.0), row("openvino", "bf16", True, 38.0)])


@pytest.fixture
def installed(monkeypatch):
    """Pretend exactly these providers (and OpenVINO precisions) are installed here."""
    def install(providers, openvino_precisions=("fp32", "fp16", "bf16")):
        monkeypatch.setattr(engines, "unavailable", lambda provider: None
                            if provider in providers else f"no {provider} here")
        monkeypatch.setattr(engines, "supported_precisions",
                            lambda p: tuple(openvino_precisions) if p == "openvino" else ("fp32",))
    return install


def test_auto_takes_the_fastest_engine_that_passed(installed):
    installed(["cpu", "openvino"])
    assert choose_engine(RECORD) == Engine("openvino", "bf16")


def test_auto_skips_a_precision_that_failed_its_check(installed):
    installed(["cpu", "openvino"])
    card = card_with([row("cpu", "fp32", True, 88.0), row("openvino", "fp32", True, 60.0),
                      row("openvino", "fp16", True, 45.0), row("openvino", "bf16", False, 38.0)])
    assert choose_engine(card) == Engine("openvino", "fp16")
    assert choose_engine(card, provider="openvino") == Engine("openvino", "fp16")
    with pytest.warns(UserWarning, match="failed this model's accuracy check"):
        assert choose_engine(card, precision="bf16") == Engine("openvino", "bf16")


def test_auto_falls_back_to_the_cpu_provider_without_openvino(installed):
    installed(["cpu"])
    assert choose_engine(RECORD) == Engine("cpu", "fp32")


def test_auto_skips_bf16_on_a_cpu_without_it(installed):
    installed(["cpu", "openvino"], openvino_precisions=("fp32",))
    assert choose_engine(RECORD) == Engine("openvino", "fp32")


def test_auto_keeps_the_cpu_provider_where_it_measured_faster(installed):
    installed(["cpu", "openvino"])
    card = card_with([row("cpu", "fp32", True, 40.0), row("openvino", "fp32", True, 45.0),
                      row("openvino", "bf16", True, 41.0)])
    assert choose_engine(card) == Engine("cpu", "fp32")
    assert choose_engine(card, precision="bf16") == Engine("openvino", "bf16")


def test_auto_without_a_record_is_the_cpu_provider_in_fp32(installed):
    installed(["cpu", "openvino"])
    assert choose_engine({}) == Engine("cpu", "fp32")
    assert choose_engine({}, provider="openvino") == Engine("openvino", "fp32")


def test_cuda_comes_first_where_installed(installed):
    installed(["cpu", "openvino", "cuda"])
    assert choose_engine(RECORD) == Engine("cuda", "fp32")


def test_auto_says_why(installed):
    installed(["cpu", "openvino"])
    assert choose_engine(RECORD).reason == \
        "auto: the fastest engine that passed this model's accuracy check and runs here"
    installed(["cpu", "openvino"], openvino_precisions=("fp32",))
    assert choose_engine(RECORD).reason.endswith("; openvino bf16 is faster: this CPU has no "
                                                 "bf16 support")
    installed(["cpu"])
    assert choose_engine(RECORD).reason.endswith("; openvino bf16 is faster: no openvino here")
    assert choose_engine({}).reason == \
        "auto: no engine that passed this model's accuracy check runs here"
    installed(["cpu", "cuda"])
    assert choose_engine(RECORD).reason == "auto: CUDA is installed"
    assert choose_engine(RECORD, provider="cpu").reason == ""


@pytest.fixture
def openvino_here(monkeypatch):
    """OpenVINO looked for afresh, here and after the test (onnxruntime's device list, the
    plugin's import and the CPU's vendor as the test sets them)."""
    engines._openvino.cache_clear()
    yield monkeypatch
    monkeypatch.undo()
    engines._openvino.cache_clear()


def test_missing_openvino_says_how_to_install_it(openvino_here):
    openvino_here.setitem(sys.modules, "onnxruntime_ep_openvino", None)  # its import fails
    with pytest.raises(EngineError, match="provider 'openvino' is not installed here; "
                                          "pip install onnxruntime-ep-openvino"):
        choose_engine(RECORD, provider="openvino")
    assert choose_engine(RECORD) == Engine("cpu", "fp32")


@pytest.mark.skipif(engines.openvino_device() is None, reason="needs onnxruntime-ep-openvino")
def test_openvino_without_a_device_for_this_cpu_says_so(openvino_here, tmp_path):
    """As on an AMD CPU: the plugin loads, but its device list has no CPU device."""
    import onnxruntime as ort

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\n")
    openvino_here.setattr(engines, "CPUINFO", str(cpuinfo))
    gpu_only = [SimpleNamespace(ep_name="CPUExecutionProvider", ep_metadata={}),
                SimpleNamespace(ep_name=engines.OPENVINO_EP, ep_metadata={"ov_device": "GPU"})]
    openvino_here.setattr(ort, "get_ep_devices", lambda: gpu_only)
    why = "onnxruntime-ep-openvino is installed but its OpenVINO offers no device for this AMD CPU"
    with pytest.raises(EngineError) as refused:
        choose_engine(RECORD, provider="openvino")
    assert str(refused.value) == why
    chosen = choose_engine(RECORD)
    assert chosen == Engine("cpu", "fp32")
    assert chosen.reason.endswith(f"; openvino bf16 is faster: {why}")


@pytest.mark.parametrize("cpuinfo, vendor", [
    ("vendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R)\n", "Intel"),
    ("vendor_id\t: AuthenticAMD\n", "AMD"),
    ("vendor_id\t: SomeoneElse\n", "SomeoneElse"),
    (None, platform.processor() or platform.machine()),
])
def test_cpu_vendor(monkeypatch, tmp_path, cpuinfo, vendor):
    path = tmp_path / "cpuinfo"
    if cpuinfo is not None:
        path.write_text(cpuinfo)
    monkeypatch.setattr(engines, "CPUINFO", str(path))
    assert engines.cpu_vendor() == vendor


@pytest.mark.parametrize("provider, precision, why", [
    ("cpu", "bf16", "bf16 needs --provider openvino"),
    ("cpu", "fp16", "fp16 needs --provider openvino"),
    ("cpu", "int8", "no int8 step graph"),
    ("openvino", "int8", "no int8 step graph"),
])
def test_a_precision_that_is_not_available_is_refused(installed, provider, precision, why):
    installed(["cpu", "openvino"])
    with pytest.raises(EngineError, match=why):
        choose_engine(RECORD, provider=provider, precision=precision)


def test_bf16_on_a_cpu_without_it_is_refused(installed):
    installed(["cpu", "openvino"], openvino_precisions=("fp32",))
    with pytest.raises(EngineError, match="no bf16 support"):
        choose_engine(RECORD, provider="openvino", precision="bf16")


def test_shipped_cards_record_the_accuracy_check():
    """Every shipped model's card carries the rows of `python -m bench precision`, the CPU
    provider in fp32 (the reference) among them, and a row that passed is within the stated
    tolerance."""
    for path in sorted(MODELS_DIR.glob("*.onnx")):
        record = NetworkStep(path, provider="cpu").card.raw["measured"]["engines"]
        rows = {(r["provider"], r["precision"]): r for r in record["rows"]}
        reference = rows[("cpu", "fp32")]
        assert reference["passed"], path.name
        tolerance = record["tolerance"]
        for engine, figures in rows.items():
            within = all(
                reference["tracking"][clip]["ap"] - got["ap"] <= tolerance["ap"]
                and reference["tracking"][clip]["mota"] - got["mota"] <= tolerance["mota"]
                and got["id_switches"] - reference["tracking"][clip]["id_switches"]
                <= tolerance["id_switches"]
                for clip, got in figures["tracking"].items())
            assert figures["passed"] == within, (path.name, engine)
            assert figures["field_error"]["frames"] >= 100


openvino_bf16 = pytest.mark.skipif(
    engines.openvino_device() is None or "bf16" not in engines.supported_precisions("openvino"),
    reason="needs onnxruntime-ep-openvino on a CPU with bf16")


@openvino_bf16
def test_openvino_bf16_fields_stay_near_fp32_over_recurrent_frames():
    """Model I-B's fields in OpenVINO bf16 against onnxruntime's CPU provider in fp32, with the
    state fed back. Tolerances: `python -m bench precision` measured a mean heatmap error of
    0.003 and a PAF error of 0.008 (max 0.15 and 0.47) over 120 frames of three clips."""
    reference = NetworkStep(MODEL_I, provider="cpu", precision="fp32")
    tested = NetworkStep(MODEL_I, provider="openvino", precision="bf16")
    assert tested.engine == Engine("openvino", "bf16")
    errors = {name: [] for name in FIELD_NAMES}
    for _, _, frame in open_video(SAMPLE).frames(max_frames=8):
        expected, got = reference(frame), tested(frame)
        for name in FIELD_NAMES:
            errors[name].append(np.abs(getattr(got, name) - getattr(expected, name)))
    for name, error in errors.items():
        assert np.mean([e.mean() for e in error]) < 0.02, name
        assert max(e.max() for e in error) < 0.8, name
        assert max(e.mean() for e in error) > 0, "bf16 gave fp32's exact fields: hint ignored?"


openvino = pytest.mark.skipif(engines.openvino_device() is None,
                              reason="needs onnxruntime-ep-openvino")


@openvino
def test_openvino_first_frame_of_a_graph_with_an_if_node_is_right():
    """OpenVINO's first inference at a new input size is wrong for Model II's If node (heatmap
    error 0.8); NetworkStep throws that run away, so fp32 fields match the CPU provider's from
    the first frame on, also at a second input size."""
    model = MODELS_DIR / "staf-II-B-coco18.onnx"
    reference = NetworkStep(model, provider="cpu", precision="fp32")
    tested = NetworkStep(model, provider="openvino", precision="fp32")
    frames = [frame for _, _, frame in open_video(SAMPLE).frames(max_frames=2)]
    for frame in (frames[0], frames[1], frames[0][:, :512]):
        if frame.shape[1] == 512:
            reference.reset()
            tested.reset()
        expected, got = reference(frame), tested(frame)
        for name in FIELD_NAMES:
            assert np.abs(getattr(got, name) - getattr(expected, name)).max() < 1e-3, name
