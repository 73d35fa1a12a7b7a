"""A frozen vision tower's output for each dataset frame, computed the first time a batch asks for that frame.

With ``train --freeze-vision`` the tower's output for a decoded frame never changes during a run, so
``train --cache-vision`` computes it once per frame and gathers it afterwards: a step then costs the backbone, the
action expert and AdamW, not the tower's forward. Frames are computed lazily because a stage with a focus
(``train --focus``) draws most of its samples from a small part of each episode. The images must reach the tower as
they were decoded, so colour augmentation (``train --augment``) cannot be combined with this cache.
"""
from __future__ import annotations

import numpy as np
import torch

from streampi.data.batches import images_to_model
from streampi.data.framecache import FrameCache


class TowerCache:
    """``cache.gather(frames)``: (B, T) global frame indices -> (B, T, V, P, Dv) tower outputs."""

    def __init__(self, tower: torch.nn.Module, frames: FrameCache, cameras: tuple[str, ...], image_size: int,
                 chunk: int = 256):
        self.tower, self.frames, self.cameras, self.image_size, self.chunk = tower, frames, cameras, image_size, chunk
        self.features: torch.Tensor | None = None  # (N, V, P, Dv), allocated at the first gather
        self.done = np.zeros(frames.num_frames, bool)

    @property
    def computed(self) -> int:
        """How many frames have their tower output stored."""
        return int(self.done.sum())

    @torch.no_grad()
    def gather(self, frames: np.ndarray) -> torch.Tensor:
        if any(p.requires_grad for p in self.tower.parameters()):
            raise RuntimeError("the tower cache needs a frozen tower (train --freeze-vision): this one still trains")
        todo = np.unique(frames)
        todo = todo[~self.done[todo]]
        device = next(self.tower.parameters()).device
        for start in range(0, len(todo), self.chunk):
            part = todo[start:start + self.chunk]
            images = images_to_model(self.frames.gather(part, self.cameras), self.image_size).to(device)  # (n, V, 3, S, S)
            out = self.tower(images.flatten(0, 1)).float()  # (n * V, P, Dv)
            out = out.reshape(len(part), len(self.cameras), *out.shape[1:])
            if self.features is None:
                self.features = torch.zeros(self.frames.num_frames, *out.shape[1:], device=device)
            self.features[torch.from_numpy(part).to(device)] = out
            self.done[part] = True
        return self.features[torch.from_numpy(np.ascontiguousarray(frames)).to(device)]
