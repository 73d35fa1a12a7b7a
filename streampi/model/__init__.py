"""StreamPI model package: configs, the batch contract, the model (added below as it lands)."""
from .config import GemmaConfig, ModelConfig, VisionConfig, preset

__all__ = ["GemmaConfig", "ModelConfig", "VisionConfig", "preset"]
