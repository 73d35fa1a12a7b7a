"""The tiny preset learns: it overfits a small fixed batch within a few hundred steps."""
import torch

from streampi.model import StreamPI, preset
from streampi.model.batch import random_batch

torch.set_num_threads(1)


def test_tiny_overfits_a_fixed_batch():
    cfg = preset("tiny")
    torch.manual_seed(0)
    model = StreamPI(cfg)
    g = torch.Generator().manual_seed(0)
    B = 3
    batch = random_batch(cfg, B, 2, g)
    batch["unit_valid"][:] = True
    # Same noise for every sample and t = 1: the noisy input x_t = noise is then identical across
    # the batch, so the loss can only fall if the expert reads each sample's prefix (images +
    # prompt) through the shared attention.
    batch["noise"] = torch.randn(1, cfg.action_horizon, cfg.action_dim, generator=g).expand(B, -1, -1).contiguous()
    batch["time"] = torch.ones(B)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.0)
    first = None
    for step in range(300):
        loss = model.loss(batch)
        first = first if first is not None else loss.item()
        if loss.item() < first / 10:
            break
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < first / 10, (step, first, loss.item())
