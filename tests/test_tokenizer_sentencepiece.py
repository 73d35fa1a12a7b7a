"""The optional SentencePiece path (real pi0.5 weights use Gemma's SentencePiece model).

No model is downloaded: the test trains a small SentencePiece model from generated text, which
exercises the same loading/encoding code a PaliGemma ``tokenizer.model`` goes through.
"""
import numpy as np
import pytest

spm = pytest.importorskip("sentencepiece")

from model_testlib import ObsStream, micro_config, random_model  # noqa: E402
from streampi.model.prompt import PromptBuilder, discretize_state  # noqa: E402
from streampi.model.tokenizer import SentencePieceTokenizer, make_tokenizer  # noqa: E402
from streampi.policy import StreamPolicy  # noqa: E402


@pytest.fixture(scope="module")
def sp_model_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("spm")
    rng = np.random.default_rng(0)
    words = ["pick", "up", "the", "cup", "that", "contains", "hidden", "object", "put", "pen", "into",
             "bottle", "sleeve", "rolling", "find", "ball", "task", "state", "action"]
    lines = []
    for _ in range(400):
        text = " ".join(rng.choice(words, size=6))
        bins = " ".join(str(b) for b in rng.integers(0, 256, 8))
        lines.append(f"Task: {text}, State: {bins};\nAction: ")
    corpus = d / "corpus.txt"
    corpus.write_text("\n".join(lines))
    prefix = d / "tok"
    spm.SentencePieceTrainer.train(input=str(corpus), model_prefix=str(prefix), vocab_size=300,
                                   model_type="bpe", pad_id=0, unk_id=3, bos_id=1, eos_id=2,
                                   # like Gemma's: text kept verbatim (newline and spaces matter)
                                   normalization_rule_name="identity", add_dummy_prefix=False,
                                   remove_extra_whitespaces=False, user_defined_symbols=["\n"],
                                   minloglevel=2)
    return str(prefix) + ".model"


def test_sentencepiece_prompt_round_trips_the_pi05_text(sp_model_path):
    tok = make_tokenizer("sentencepiece", sp_model_path)
    assert isinstance(tok, SentencePieceTokenizer) and tok.vocab_size == 300
    ids = tok.encode_prompt("pick up the cup", [0, 17, 255])
    assert ids[0] == tok.bos_id
    assert tok.decode(ids[1:]) == "Task: pick up the cup, State: 0 17 255;\nAction: "


def test_sentencepiece_needs_a_local_model_file():
    with pytest.raises(ValueError, match="model_path"):
        make_tokenizer("sentencepiece")


def test_policy_runs_with_a_sentencepiece_prompt(sp_model_path):
    cfg = micro_config(vocab_size=300, tokenizer="sentencepiece", max_prompt_len=80)
    tok = SentencePieceTokenizer(sp_model_path)
    builder = PromptBuilder(cfg, tok)
    tokens, valid = builder("Pick up the cup", np.zeros(14, np.float32))
    expected = tok.encode_prompt("pick up the cup", discretize_state(np.zeros(14), cfg.state_dim).tolist())
    assert list(tokens[valid]) == expected and not tokens[~valid].any()

    policy = StreamPolicy(random_model(cfg), frames=3, tokenizer=tok)
    stream = ObsStream(cfg.vision.image_size, instruction="pick up the cup")
    for _ in range(4):
        chunk = policy.step(stream(), noise=stream.noise(cfg))
        assert chunk.actions.shape == (cfg.action_horizon, 14) and np.isfinite(chunk.actions).all()
