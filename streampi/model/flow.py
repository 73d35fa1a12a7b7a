"""Flow matching (pi0): the training target, the loss, the time embedding and the Euler sampler.

Convention: t = 1 is pure noise, t = 0 the data. x_t = t * eps + (1 - t) * a, the model predicts
the velocity u = eps - a, sampling integrates dx/dt = v from t = 1 to 0 in N Euler steps.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import torch


def sample_time(batch: int, generator: torch.Generator | None = None, device=None, alpha: float = 1.5) -> torch.Tensor:
    """t ~ Beta(alpha, 1) * 0.999 + 0.001 (pi0.5: alpha = 1.5). Beta(a, 1) has CDF x^a, so U^(1/a)
    samples it exactly. A larger alpha puts more of the loss near t = 1 (pure noise), the only
    times at which the model cannot read which mode (e.g. which cup) from the noisy actions
    themselves and must take it from the observation."""
    u = torch.rand(batch, generator=generator, device=device)
    return u.pow(1.0 / alpha) * 0.999 + 0.001


def noisy_actions(actions: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """x_t and the target velocity u for actions/noise (B, H, A) and t (B,)."""
    tt = t[:, None, None]
    return tt * noise + (1 - tt) * actions, noise - actions


def flow_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """MSE over valid action steps (valid (B, H) bool); padded steps past an episode end don't count."""
    err = (pred.float() - target.float()).pow(2).mean(-1)  # (B, H)
    w = valid.float()
    return (err * w).sum() / w.sum().clamp_min(1.0)


def time_embedding(t: torch.Tensor, dim: int, min_period: float, max_period: float) -> torch.Tensor:
    """Sine-cosine embedding of t (B,) -> (B, dim), periods spaced geometrically."""
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float64, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    angle = t.to(torch.float64)[:, None] * (2 * math.pi / period)[None]
    return torch.cat([angle.sin(), angle.cos()], dim=-1).float()


def euler_times(num_steps: int) -> list[float]:
    """The t at which each Euler step evaluates the velocity: 1, 1 + dt, ..., dt = -1/num_steps."""
    dt = -1.0 / num_steps
    return [1.0 + i * dt for i in range(num_steps)]


def euler(velocity: Callable[[torch.Tensor, torch.Tensor, int], torch.Tensor], noise: torch.Tensor, num_steps: int) -> torch.Tensor:
    """Integrate from x(1) = noise to x(0) with dt = -1/num_steps; velocity(x, t (B,), step) -> (B, H, A)."""
    dt = -1.0 / num_steps
    x = noise
    B = noise.shape[0]
    for i, ti in enumerate(euler_times(num_steps)):
        t = torch.full((B,), ti, device=noise.device, dtype=torch.float32)
        x = x + dt * velocity(x, t, i)
    return x
