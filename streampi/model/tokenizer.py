"""Tokenizers for the prompt. Default: byte-level (no downloads). Optional: SentencePiece (real pi0.5).

Byte-level vocabulary (515 ids): 0 pad, 1 bos, 2 eos, 3..258 the UTF-8 bytes, 259..514 the 256
state-bin symbols "0".."255". The state bins are written as text in the prompt, as pi0.5 does;
the byte tokenizer just spells each bin number with one symbol instead of 1-3 digit bytes, which
keeps the prompt short enough for CPU training. ``decode`` gives back the very same text.

``bytes_compact`` (518 ids) adds one symbol for each of the template's three fixed pieces ("Task: ",
", State: ", ";\nAction: "), as Gemma's vocabulary has a token or two for each: spelled in bytes they were
25 of the shell game's 53 prompt tokens. Same text, same state symbols; its prompts are 22 tokens shorter.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

PAD, BOS, EOS = 0, 1, 2


class ByteTokenizer:
    byte_offset = 3
    bin_offset = 3 + 256
    vocab_size = 3 + 256 + 256
    pad_id, bos_id, eos_id = PAD, BOS, EOS
    fixed_length_state = True  # one token per state bin: the prompt length depends only on the instruction
    pieces: dict[int, str] = {}  # symbols that stand for a whole piece of the template (CompactByteTokenizer)

    def encode(self, text: str) -> list[int]:
        return [b + self.byte_offset for b in text.encode("utf-8")]

    def prompt_parts(self, task: str) -> tuple[list[int], list[int]]:
        """The ids before and after the state's symbols: bos ``"Task: {task}, State: "`` and ``";\\nAction: "``."""
        return [BOS, *self.encode(f"Task: {task}, State: ")], self.encode(";\nAction: ")

    def encode_prompt(self, task: str, bins: Sequence[int]) -> list[int]:
        """``"Task: {task}, State: {b0 b1 ...};\\nAction: "`` with one symbol per state bin, after bos."""
        return self.encode_prompts(task, np.asarray(bins, np.int64).reshape(1, -1))[0].tolist()

    def encode_prompts(self, task: str, bins: np.ndarray) -> np.ndarray:
        """``encode_prompt`` for many states of one task at once: (N, D) bins -> (N, len) ids. One symbol per bin
        makes every row the same length; a dataset's 50 000 frames take milliseconds instead of seconds."""
        b = np.asarray(bins, np.int64)
        if b.size and (b.min() < 0 or b.max() > 255):
            raise ValueError("state bins must lie in 0..255")
        before, after = self.prompt_parts(task)
        n = b.shape[0]
        return np.concatenate([np.tile(np.array(before, np.int64), (n, 1)), b + self.bin_offset,
                               np.tile(np.array(after, np.int64), (n, 1))], axis=1)

    def decode(self, ids: Sequence[int]) -> str:
        buf = bytearray()
        bins: list[str] = []
        for i in ids:
            i = int(i)
            if self.bin_offset <= i < self.bin_offset + 256:
                bins.append(str(i - self.bin_offset))
                continue
            if bins:
                buf.extend(" ".join(bins).encode())
                bins = []
            if self.byte_offset <= i < self.bin_offset:
                buf.append(i - self.byte_offset)
            elif i in self.pieces:
                buf.extend(self.pieces[i].encode())
        if bins:
            buf.extend(" ".join(bins).encode())
        return buf.decode("utf-8", errors="replace")


class CompactByteTokenizer(ByteTokenizer):
    """The byte tokenizer with one symbol per fixed template piece (ids 515-517)."""

    TASK, STATE, ACTION = 515, 516, 517
    pieces = {TASK: "Task: ", STATE: ", State: ", ACTION: ";\nAction: "}
    vocab_size = 518

    def prompt_parts(self, task: str) -> tuple[list[int], list[int]]:
        return [BOS, self.TASK, *self.encode(task), self.STATE], [self.ACTION]


class SentencePieceTokenizer:
    """The PaliGemma/Gemma SentencePiece model (for real pi0.5 weights). Needs the ``sentencepiece``
    package and a local ``.model`` file; nothing is downloaded."""

    def __init__(self, model_path: str):
        try:
            import sentencepiece  # noqa: PLC0415 - optional dependency
        except ImportError as e:
            raise ImportError("SentencePieceTokenizer needs the 'sentencepiece' package (pip install sentencepiece)") from e
        if not Path(model_path).is_file():  # sentencepiece itself raises a bare RuntimeError
            raise FileNotFoundError(f"SentencePiece model file not found: {model_path}")
        self._sp = sentencepiece.SentencePieceProcessor(model_file=str(model_path))
        self.vocab_size = self._sp.get_piece_size()
        self.pad_id, self.bos_id, self.eos_id = 0, self._sp.bos_id(), self._sp.eos_id()

    def encode(self, text: str) -> list[int]:
        return list(self._sp.encode(text))

    def encode_prompt(self, task: str, bins: Sequence[int]) -> list[int]:
        text = f"Task: {task}, State: {' '.join(str(int(b)) for b in bins)};\nAction: "
        return [self.bos_id, *self.encode(text)]

    def decode(self, ids: Sequence[int]) -> str:
        return self._sp.decode([int(i) for i in ids if int(i) != self.pad_id])


def make_tokenizer(kind: str = "bytes", model_path: str | None = None):
    if kind == "bytes":
        return ByteTokenizer()
    if kind == "bytes_compact":
        return CompactByteTokenizer()
    if kind == "sentencepiece":
        if not model_path:
            raise ValueError("tokenizer 'sentencepiece' needs model_path to a local .model file")
        return SentencePieceTokenizer(model_path)
    raise ValueError(f"unknown tokenizer {kind!r}")
