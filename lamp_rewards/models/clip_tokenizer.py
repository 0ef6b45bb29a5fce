"""The CLIP byte-pair tokenizer, built offline from the vendored OpenAI vocabulary.

CLIP and X-CLIP share OpenAI's tokenizer. Its vocabulary (``bpe_simple_vocab_16e6.txt.gz``, MIT,
see ``lamp_rewards/assets/clip/``) ships with this package, so a bare checkpoint (OpenAI's
TorchScript ``ViT-B-32.pt``, or a model directory saved without tokenizer files) still tokenizes
without a download or an ``open_clip`` dependency. The ids match OpenAI's ``clip.tokenize``:
``"a photo of a cat"`` -> ``[49406, 320, 1125, 539, 320, 2368, 49407]``.
"""

from __future__ import annotations

import gzip
import html
import json
import tempfile
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from pathlib import Path

import torch
from transformers import CLIPTokenizer, PreTrainedTokenizerBase

VOCAB_FILE = "bpe_simple_vocab_16e6.txt.gz"
START_TOKEN = "<|startoftext|>"
END_TOKEN = "<|endoftext|>"
# OpenAI's SimpleTokenizer keeps the first 49152 - 256 - 2 merges of the file (after its header).
NUM_MERGES = 49152 - 256 - 2
TOKENIZER_FILES = ("tokenizer.json", "vocab.json")


def vocab_path() -> Path:
    """Path of the vendored BPE vocabulary."""
    return Path(str(resources.files("lamp_rewards").joinpath("assets", "clip", VOCAB_FILE)))


def bytes_to_unicode() -> dict[int, str]:
    """OpenAI's byte -> printable-character table of byte-level BPE (same order, same ids)."""
    printable = (
        list(range(ord("!"), ord("~") + 1))
        + list(range(ord("¡"), ord("¬") + 1))
        + list(range(ord("®"), ord("ÿ") + 1))
    )
    codes = printable[:]
    extra = 0
    for byte in range(256):
        if byte not in printable:
            printable.append(byte)
            codes.append(256 + extra)
            extra += 1
    return dict(zip(printable, map(chr, codes), strict=True))


def clip_vocab_and_merges(
    path: str | Path | None = None,
) -> tuple[dict[str, int], list[tuple[str, str]]]:
    """The vocabulary and merges exactly as OpenAI's ``SimpleTokenizer`` builds them."""
    with gzip.open(path or vocab_path(), "rt", encoding="utf-8") as handle:
        lines = handle.read().split("\n")
    merges = [tuple(line.split()) for line in lines[1 : NUM_MERGES + 1]]
    tokens = list(bytes_to_unicode().values())
    tokens += [token + "</w>" for token in tokens]
    tokens += ["".join(merge) for merge in merges]
    tokens += [START_TOKEN, END_TOKEN]
    return {token: i for i, token in enumerate(tokens)}, merges  # type: ignore[return-value]


@lru_cache(maxsize=1)
def vendored_clip_tokenizer() -> PreTrainedTokenizerBase:
    """OpenAI's CLIP tokenizer from the vendored vocabulary (built once per process)."""
    vocab, merges = clip_vocab_and_merges()
    try:  # transformers >= 5: a tokenizers-backed CLIPTokenizer takes the tables directly
        return CLIPTokenizer(vocab=vocab, merges=merges)
    except TypeError:  # transformers 4: the tokenizer wants vocab.json + merges.txt files
        from transformers import CLIPTokenizerFast

        with tempfile.TemporaryDirectory() as tmp:
            vocab_file, merges_file = Path(tmp, "vocab.json"), Path(tmp, "merges.txt")
            vocab_file.write_text(json.dumps(vocab), encoding="utf-8")
            merges_file.write_text(
                "#version: 0.2\n" + "\n".join(" ".join(m) for m in merges), encoding="utf-8"
            )
            return CLIPTokenizerFast(vocab_file=str(vocab_file), merges_file=str(merges_file))


def clip_tokenizer(checkpoint_dir: str | Path | None = None) -> PreTrainedTokenizerBase:
    """The tokenizer saved with a checkpoint directory if it has one, else the vendored one."""
    if checkpoint_dir is not None and any(
        Path(checkpoint_dir, name).is_file() for name in TOKENIZER_FILES
    ):
        return CLIPTokenizer.from_pretrained(str(checkpoint_dir), local_files_only=True)
    return vendored_clip_tokenizer()


def tokenize(
    tokenizer: PreTrainedTokenizerBase,
    texts: Sequence[str],
    max_length: int,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``input_ids`` and ``attention_mask`` ``[N, L]`` on ``device``, padded to the longest text
    and truncated to the model's context (the end token is kept, as OpenAI's truncation does).

    HTML entities are unescaped first, as OpenAI's ``basic_clean`` does (``ftfy`` is not applied:
    it only repairs mis-decoded text)."""
    cleaned = [html.unescape(html.unescape(text)) for text in texts]
    batch = tokenizer(
        cleaned, padding=True, truncation=True, max_length=max_length, return_tensors="pt"
    )
    return batch["input_ids"].to(device), batch["attention_mask"].to(device)
