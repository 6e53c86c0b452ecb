"""Which onnxruntime execution provider runs a step graph, and at which precision.

cpu is onnxruntime's own CPU provider (fp32). openvino is Intel's OpenVINO, reached through the
plugin execution provider `onnxruntime-ep-openvino` (fp32; fp16 and bf16 through OpenVINO's
precision hint on CPUs that have them: AVX512-FP16, AVX512-BF16 or AMX). cuda is
onnxruntime-gpu's CUDA provider (fp32).

`auto` decides from the model card's engine record (accuracy from `python -m bench
precision`, speed from `python -m bench engines`): the fastest provider and precision that
passed their accuracy check for that model, where they are available here; CUDA first where it
is installed; onnxruntime's CPU provider in fp32 where the card has no record. The Engine it
returns says why (Engine.reason), and where a provider cannot run here, `unavailable` says why.
"""

import functools
import json
import os
import platform
import tempfile
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

PROVIDERS = ("auto", "cpu", "openvino", "cuda")
PRECISIONS = ("auto", "fp32", "fp16", "bf16", "int8")
OPENVINO_EP = "OpenVINOExecutionProvider"
OPENVINO_PRECISION_HINTS = {"fp32": "f32", "fp16": "f16", "bf16": "bf16"}
OPENVINO_CAPABILITIES = {"fp16": "FP16", "bf16": "BF16"}
INSTALL_OPENVINO = "pip install onnxruntime-ep-openvino (x86-64 Linux or Windows)"
CPUINFO = "/proc/cpuinfo"  # Linux's; elsewhere the platform module says who made the CPU
CPU_VENDORS = {"GenuineIntel": "Intel", "AuthenticAMD": "AMD", "HygonGenuine": "Hygon"}


class EngineError(Exception):
    """The asked-for provider or precision cannot run here (one line, meant for users)."""


@dataclass(frozen=True)
class Engine:
    provider: str  # cpu, openvino or cuda
    precision: str  # fp32 or bf16
    reason: str = field(default="", compare=False)  # why auto chose it; "" where asked for

    def __str__(self):
        return f"{self.provider} {self.precision}"


def openvino_device():
    """The OpenVINO CPU device of the plugin execution provider, or None where OpenVINO cannot
    run here (unavailable("openvino") says why)."""
    return _openvino()[0]


@functools.cache
def _openvino():
    """(the OpenVINO CPU device, None), or (None, why OpenVINO cannot run here)."""
    import onnxruntime as ort

    try:
        import onnxruntime_ep_openvino
    except ImportError:
        return None, f"provider 'openvino' is not installed here; {INSTALL_OPENVINO}"
    failure = _registered(onnxruntime_ep_openvino.get_library_path())
    if failure is not None:
        return None, failure
    device = next((device for device in ort.get_ep_devices() if device.ep_name == OPENVINO_EP
                   and device.ep_metadata.get("ov_device") == "CPU"), None)
    if device is None:
        return None, ("onnxruntime-ep-openvino is installed but its OpenVINO offers no device "
                      f"for this {cpu_vendor()} CPU")
    return device, None


@functools.cache
def _registered(library_path):
    """None once the OpenVINO plugin at `library_path` is registered with onnxruntime (once
    a process), else why it cannot be."""
    import onnxruntime as ort

    if not hasattr(ort, "register_execution_provider_library"):
        return (f"onnxruntime {ort.__version__} cannot load onnxruntime-ep-openvino (1.23 and "
                "newer can)")
    try:
        ort.register_execution_provider_library(OPENVINO_EP, library_path)
    except Exception as error:  # noqa: BLE001 -- e.g. a plugin built for another onnxruntime
        return (f"onnxruntime-ep-openvino is installed but onnxruntime {ort.__version__} "
                f"cannot load it: {str(error).strip().splitlines()[0]}")
    return None


def cpu_vendor():
    """Who made this CPU (AMD, Intel, ...): the vendor_id of /proc/cpuinfo where there is one,
    else what the platform module says."""
    try:
        with open(CPUINFO, encoding="utf-8", errors="replace") as cpuinfo:
            described = next((line.partition(":")[2] for line in cpuinfo
                              if line.startswith("vendor_id")), "")
    except OSError:
        described = ""
    described = described.strip() or platform.processor() or platform.machine()
    return next((name for vendor_id, name in CPU_VENDORS.items() if vendor_id in described),
                described)


def supported_precisions(provider):
    """Precisions the provider can run here (int8 would need int8 step graphs; none ship)."""
    if provider != "openvino":
        return ("fp32",)
    capabilities = openvino_device().ep_metadata.get("OPTIMIZATION_CAPABILITIES", "").split()
    return ("fp32",) + tuple(precision for precision, name in OPENVINO_CAPABILITIES.items()
                             if name in capabilities)


def unavailable(provider):
    """Why the provider cannot run here (one line), or None where it can; OpenVINO's plugin is
    loaded only when asked about."""
    if provider == "cpu":
        return None
    if provider == "openvino":
        return _openvino()[1]
    import onnxruntime as ort

    return None if "CUDAExecutionProvider" in ort.get_available_providers() else \
        "provider 'cuda' is not installed here; pip install onnxruntime-gpu"


def installed(provider):
    """Whether the provider can run here."""
    return unavailable(provider) is None


def engine_record(card):
    """The card's accuracy-checked engines: rows of provider, precision, passed (its accuracy
    check, `python -m bench precision`) and step_ms (median at 368 x 496, `python -m bench
    engines`)."""
    return (card.get("measured") or {}).get("engines", {}).get("rows", [])


def choose_engine(card, provider="auto", precision="auto"):
    """The Engine for this model card and request; EngineError when it cannot run here."""
    if provider not in PROVIDERS:
        raise EngineError(f"unknown provider {provider!r}; expected {', '.join(PROVIDERS)}")
    if precision not in PRECISIONS:
        raise EngineError(f"unknown precision {precision!r}; expected {', '.join(PRECISIONS)}")
    asked_for = precision
    reason = ""
    if provider == "auto":
        provider, reason = _auto_provider(card, precision)
    why = unavailable(provider)
    if why is not None:
        raise EngineError(why)
    if precision == "auto":
        precision = next((row["precision"] for row in _fastest_passed(card)
                          if row["provider"] == provider
                          and row["precision"] in supported_precisions(provider)), "fp32")
    if precision not in supported_precisions(provider):
        why = "no int8 step graph ships for this model" if precision == "int8" else \
            _no_support(precision) if provider == "openvino" else \
            f"it runs fp32 only; {precision} needs --provider openvino" if provider == "cpu" else \
            "it runs fp32 only"
        raise EngineError(f"precision {precision} is not available on {provider} ({why}); "
                          f"available: {', '.join(supported_precisions(provider))}")
    failed = [row for row in engine_record(card) if row.get("passed") is False
              and (row["provider"], row["precision"]) == (provider, precision)]
    if asked_for != "auto" and failed:
        warnings.warn(f"{provider} {precision} failed this model's accuracy check (its card: "
                      "measured.engines); --precision auto would not pick it")
    return Engine(provider, precision, reason)


def _no_support(precision):
    return f"this CPU has no {precision} support"


def _fastest_passed(card):
    rows = [row for row in engine_record(card) if row.get("passed") and "step_ms" in row]
    return sorted(rows, key=lambda row: row["step_ms"])


def _auto_provider(card, precision):
    """The provider auto takes for `precision` (auto or one), and why, as Engine.reason."""
    if installed("cuda"):
        return "cuda", "auto: CUDA is installed"
    skipped = ""  # why the fastest engine skipped did not run here
    for row in _fastest_passed(card):
        if precision not in ("auto", row["precision"]):
            continue
        why = unavailable(row["provider"])
        if why is None and row["precision"] not in supported_precisions(row["provider"]):
            why = _no_support(row["precision"])
        if why is None:
            return row["provider"], ("auto: the fastest engine that passed this model's "
                                     f"accuracy check and runs here{skipped}")
        skipped = skipped or f"; {row['provider']} {row['precision']} is faster: {why}"
    provider = "openvino" if precision in ("fp16", "bf16") and installed("openvino") else "cpu"
    return provider, f"auto: no engine that passed this model's accuracy check runs here{skipped}"


@contextmanager
def session_arguments(engine, threads=0):
    """(SessionOptions, providers) for onnxruntime.InferenceSession on this engine.

    OpenVINO takes its settings from a JSON file (`load_config`), read when the session is
    created; the file lives until the `with` block ends."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    if engine.provider == "cpu":
        # The memory pattern plans one block for every intermediate of a run: about 40 MB more
        # peak RSS for Model I-B at 368 x 496 than allocating from the arena as tensors die, at
        # the same speed (bench/experiments/memory_pattern.py).
        options.enable_mem_pattern = False
    if engine.provider != "openvino":
        yield options, ["CUDAExecutionProvider", "CPUExecutionProvider"] \
            if engine.provider == "cuda" else ["CPUExecutionProvider"]
        return
    settings = {"INFERENCE_PRECISION_HINT": OPENVINO_PRECISION_HINTS[engine.precision],
                "PERFORMANCE_HINT": "LATENCY"}
    if threads:
        settings["INFERENCE_NUM_THREADS"] = str(threads)
    handle, config_path = tempfile.mkstemp(prefix="staf-openvino-", suffix=".json")
    try:
        with os.fdopen(handle, "w") as config:
            json.dump({"CPU": settings}, config)
        options.add_provider_for_devices([openvino_device()], {"load_config": config_path})
        yield options, None
    finally:
        os.unlink(config_path)
