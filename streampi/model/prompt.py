"""The per-unit prompt: instruction + discretized state, ``"Task: ..., State: ...;\\nAction: "``.

The state is first quantile-normalized (normalize.py), zero-padded to config.state_dim, clipped
to [-1, 1] and binned into 256 equal bins (bin = floor((x + 1) / 2 * 256), 1.0 -> 255), as pi0.5.
The instruction is lower-cased and stripped like openpi does. A prompt longer than
config.max_prompt_len is an error (nothing is silently cut).
"""
from __future__ import annotations

import numpy as np

from .config import ModelConfig
from .tokenizer import make_tokenizer


def discretize_states(norm_states: np.ndarray, dim: int, bins: int = 256) -> np.ndarray:
    """(N, D) normalized states -> (N, dim) int bins in 0..bins-1 (zero-padded to dim first)."""
    s = np.asarray(norm_states, np.float32)
    if s.ndim != 2:
        raise ValueError(f"states must be (N, D), got shape {s.shape}")
    if s.shape[1] > dim:
        raise ValueError(f"state has {s.shape[1]} dims, the model takes at most {dim}")
    if not np.all(np.isfinite(s)):
        raise ValueError("state contains NaN or inf")
    s = np.pad(s, ((0, 0), (0, dim - s.shape[1])))
    edges = np.linspace(-1.0, 1.0, bins + 1)[:-1]
    return (np.digitize(np.clip(s, -1.0, 1.0), edges) - 1).astype(np.int64)


def discretize_state(norm_state: np.ndarray, dim: int, bins: int = 256) -> np.ndarray:
    """(D,) normalized state -> (dim,) int bins in 0..bins-1 (zero-padded to dim first)."""
    return discretize_states(np.asarray(norm_state, np.float32).reshape(1, -1), dim, bins)[0]


def state_token_mask(tokens: np.ndarray, tokenizer) -> np.ndarray:
    """Where the state-bin symbols are in prompt ``tokens`` (any shape): True on the state's tokens.
    Used to hide the state from the model (``state_dropout`` in training, ``hide_state`` in the policy)
    by marking those tokens invalid; only the byte tokenizer spells the state with symbols of its own."""
    offset = getattr(tokenizer, "bin_offset", None)
    if offset is None:
        raise ValueError(f"hiding the state needs the byte tokenizer (its state-bin symbols), not {type(tokenizer).__name__}")
    t = np.asarray(tokens)
    return (t >= offset) & (t < offset + 256)


def clean_instruction(text: str) -> str:
    return text.strip().replace("_", " ").replace("\n", " ").lower()


class PromptBuilder:
    """Builds (tokens (L,) int64, valid (L,) bool) for one unit; shared by data pipeline and policy."""

    def __init__(self, config: ModelConfig, tokenizer=None):
        self.config = config
        self.tokenizer = tokenizer or make_tokenizer(config.tokenizer)
        if self.tokenizer.vocab_size > config.vocab_size:
            raise ValueError(f"tokenizer vocab {self.tokenizer.vocab_size} > model vocab {config.vocab_size}")

    def _check_length(self, instruction: str, n: int) -> None:
        if n > self.config.max_prompt_len:
            raise ValueError(f"prompt for instruction {instruction!r} is {n} tokens; the model's "
                             f"max_prompt_len is {self.config.max_prompt_len} (shorten the instruction)")

    def ids(self, instruction: str, norm_state: np.ndarray) -> list[int]:
        bins = discretize_state(norm_state, self.config.state_dim, self.config.state_bins)
        ids = self.tokenizer.encode_prompt(clean_instruction(instruction), bins.tolist())
        self._check_length(instruction, len(ids))
        return ids

    def __call__(self, instruction: str, norm_state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ids = self.ids(instruction, norm_state)
        L = self.config.max_prompt_len
        tokens = np.full(L, self.tokenizer.pad_id, np.int64)
        tokens[: len(ids)] = ids
        valid = np.arange(L) < len(ids)
        return tokens, valid

    def many(self, instruction: str, norm_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``self(instruction, s)`` for every row s of the (N, D) states, as (N, L) tokens and valid; in one go where
        the tokenizer spells every state with the same number of symbols (``encode_prompts``), else row by row."""
        encode = getattr(self.tokenizer, "encode_prompts", None)
        if encode is None:
            tokens = np.zeros((len(norm_states), self.config.max_prompt_len), np.int64)
            valid = np.zeros(tokens.shape, bool)
            for i, state in enumerate(norm_states):
                tokens[i], valid[i] = self(instruction, state)
            return tokens, valid
        bins = discretize_states(norm_states, self.config.state_dim, self.config.state_bins)
        ids = encode(clean_instruction(instruction), bins)  # (N, n)
        n, L = ids.shape[1], self.config.max_prompt_len
        self._check_length(instruction, n)
        tokens = np.full((len(ids), L), self.tokenizer.pad_id, np.int64)
        tokens[:, :n] = ids
        return tokens, np.broadcast_to(np.arange(L) < n, tokens.shape).copy()
