"""The ONNX step models STAF ships; each carries its model card in its ONNX metadata."""

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent
DEFAULT_MODEL = MODELS_DIR / "staf-I-B-coco18.onnx"
