"""StreamPI model package: configs, the batch contract, the model, tokenizer/prompt/normalizer."""
from .config import GemmaConfig, ModelConfig, VisionConfig, preset
from .model import StreamPI

__all__ = ["GemmaConfig", "ModelConfig", "StreamPI", "VisionConfig", "preset"]
