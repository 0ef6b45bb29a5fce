"""CLIP-ZeST: the reward of frame ``i`` is how far it moved from the first frame in the direction
from the inverted instruction to the instruction, in CLIP space.

    r_i = (F(s_i) - F(s_0)) . (L(x) - L(x_0))

``F`` and ``L`` are CLIP's L2-normalised image and text embeddings, ``s_0`` the episode's first
frame and ``x_0`` an instruction that inverts ``x`` ("close the drawer" for "open the drawer"),
as in the LAMP paper's ZeST baseline. ``x_0`` comes from a word/phrase substitution table
(:data:`DEFAULT_INVERSIONS`, overridable at load time or per call with ``negative=``); when no
entry matches, :data:`NEUTRAL_NEGATIVE` stands in. ``x_0`` must differ from ``x``: the reference
code encoded the same text twice, which makes the reward identically zero; this one refuses that.

Checkpoints: a transformers ``CLIPModel`` directory (``save_pretrained`` layout), or OpenAI's
TorchScript ``ViT-B-32.pt`` (converted in memory by :func:`convert_openai_checkpoint`).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from transformers import CLIPConfig, CLIPModel, PreTrainedTokenizerBase

from lamp_rewards.models.base import RewardModel, default_device
from lamp_rewards.models.clip_common import (
    CLIP_MEAN,
    CLIP_STD,
    ImagePreprocessor,
    embed_text,
    require_checkpoint,
    require_model_dir,
    steps_tensor,
)
from lamp_rewards.models.clip_tokenizer import clip_tokenizer

EXPECTED = (
    "a transformers CLIPModel directory (save_pretrained: config.json + weights), "
    "or OpenAI's TorchScript ViT-B-32.pt"
)

# The instruction used as x_0 when the table has nothing to invert: an instruction that asks for
# no change, so L(x) - L(x_0) still points from "nothing happens" towards the task.
NEUTRAL_NEGATIVE = "do nothing."

# Verb forms (base, 3rd person, past, participle, gerund) that invert each other.
# fmt: off
_VERB_PAIRS: list[tuple[tuple[str, ...], tuple[str, ...]]] = [
    (("open", "opens", "opened", "opened", "opening"),
     ("close", "closes", "closed", "closed", "closing")),
    (("pick up", "picks up", "picked up", "picked up", "picking up"),
     ("put down", "puts down", "put down", "put down", "putting down")),
    (("lift", "lifts", "lifted", "lifted", "lifting"),
     ("lower", "lowers", "lowered", "lowered", "lowering")),
    (("push", "pushes", "pushed", "pushed", "pushing"),
     ("pull", "pulls", "pulled", "pulled", "pulling")),
    (("turn on", "turns on", "turned on", "turned on", "turning on"),
     ("turn off", "turns off", "turned off", "turned off", "turning off")),
    (("switch on", "switches on", "switched on", "switched on", "switching on"),
     ("switch off", "switches off", "switched off", "switched off", "switching off")),
    (("take off", "takes off", "took off", "taken off", "taking off"),
     ("put on", "puts on", "put on", "put on", "putting on")),
    (("insert", "inserts", "inserted", "inserted", "inserting"),
     ("remove", "removes", "removed", "removed", "removing")),
    (("grasp", "grasps", "grasped", "grasped", "grasping"),
     ("release", "releases", "released", "released", "releasing")),
    (("fill", "fills", "filled", "filled", "filling"),
     ("empty", "empties", "emptied", "emptied", "emptying")),
    (("stack", "stacks", "stacked", "stacked", "stacking"),
     ("unstack", "unstacks", "unstacked", "unstacked", "unstacking")),
    (("lock", "locks", "locked", "locked", "locking"),
     ("unlock", "unlocks", "unlocked", "unlocked", "unlocking")),
    (("fold", "folds", "folded", "folded", "folding"),
     ("unfold", "unfolds", "unfolded", "unfolded", "unfolding")),
]
# Two-way word swaps (directions, containment, states).
_WORD_PAIRS = [
    ("in", "out"), ("inside", "outside"), ("up", "down"), ("on", "off"), ("left", "right"),
    ("forward", "backward"), ("forwards", "backwards"), ("above", "below"),
    ("clockwise", "counterclockwise"), ("raised", "lowered"), ("full", "empty"),
]
# One-way entries, where the reverse already has a better inverse above.
_ONE_WAY = {
    "in": "out of", "into": "out of", "onto": "off", "out of": "into", "towards": "away from",
    "toward": "away from", "away from": "towards", "raise": "lower", "raises": "lowers",
    "raising": "lowering", "grab": "release", "grabs": "releases", "grabbed": "released",
    "grip": "release", "grips": "releases", "gripped": "released", "hold": "release",
    "holds": "releases", "held": "released", "seize": "release", "seized": "released",
    "anticlockwise": "clockwise",
}
# fmt: on


def _build_default_inversions() -> dict[str, str]:
    table: dict[str, str] = {}
    for forward, backward in _VERB_PAIRS:
        for a, b in zip(forward, backward, strict=True):
            table.setdefault(a, b)
            table.setdefault(b, a)  # first form wins: "put down" -> "pick up", not "picked up"
    for a, b in _WORD_PAIRS:
        table.setdefault(a, b)
        table.setdefault(b, a)
    return {**table, **_ONE_WAY}


DEFAULT_INVERSIONS: dict[str, str] = _build_default_inversions()


class Inverter:
    """Word/phrase substitution in one pass: longest phrase first, whole words only, case-blind
    matching that keeps a leading capital ("Pick up the mug" -> "Put down the mug")."""

    def __init__(self, table: Mapping[str, str], neutral: str = NEUTRAL_NEGATIVE):
        self.table = {" ".join(k.lower().split()): v for k, v in table.items()}
        self.neutral = neutral
        phrases = sorted(self.table, key=len, reverse=True)
        alternatives = "|".join(r"\s+".join(map(re.escape, p.split())) for p in phrases)
        self.pattern = re.compile(rf"\b(?:{alternatives})\b", re.IGNORECASE) if phrases else None

    def _swap(self, match: re.Match[str]) -> str:
        found = match.group(0)
        replacement = self.table[" ".join(found.lower().split())]
        return replacement[:1].upper() + replacement[1:] if found[:1].isupper() else replacement

    def __call__(self, instruction: str) -> str:
        """The inverted instruction, or :attr:`neutral` when nothing in the table matches."""
        if self.pattern is None:
            return self.neutral
        inverted, count = self.pattern.subn(self._swap, instruction)
        return inverted if count else self.neutral


def invert_instruction(instruction: str, inversions: Mapping[str, str] | None = None) -> str:
    """``instruction`` with the built-in table (updated with ``inversions``) applied."""
    return Inverter({**DEFAULT_INVERSIONS, **(inversions or {})})(instruction)


class ClipZestRewardModel(RewardModel):
    """ZeST rewards from a frozen CLIP; frame features are CLIP's normalised image embeddings."""

    name = "clip-zest"
    text_bound = 1.0  # unit-norm projected embeddings

    def __init__(
        self,
        model: CLIPModel,
        tokenizer: PreTrainedTokenizerBase,
        preprocess: ImagePreprocessor,
        device: str | torch.device | None = None,
        bf16: bool | None = None,
        inversions: Mapping[str, str] | None = None,
    ):
        super().__init__(device, bf16)
        self.model = model.eval().requires_grad_(False).to(self.device)
        self.tokenizer = tokenizer
        self.preprocess = preprocess
        self.text_dim = int(model.config.projection_dim)
        self.invert = Inverter({**DEFAULT_INVERSIONS, **(inversions or {})})

    def _encode_frames(self, pixels: torch.Tensor) -> torch.Tensor:
        pooled = self.model.vision_model(pixel_values=self.preprocess(pixels)).pooler_output
        return F.normalize(self.model.visual_projection(pooled).float(), dim=-1)

    def _encode_text(self, texts: list[str]) -> torch.Tensor:
        embeddings = embed_text(self.model, self.tokenizer, texts, self.device)
        return F.normalize(embeddings.float(), dim=-1)

    def instruction_context(self, instruction: str, negative: str | None = None) -> torch.Tensor:
        """``L(x) - L(x_0)``; ``x_0`` is ``negative`` if given, else the inverted instruction."""
        negative = self.invert(instruction) if negative is None else negative
        if " ".join(negative.lower().split()) == " ".join(instruction.lower().split()):
            raise ValueError(
                f"the negative instruction equals the instruction ({instruction!r}): "
                "the ZeST reward would be identically zero"
            )
        positive, negative_embedding = self.encode_text([instruction, negative])
        return positive - negative_embedding

    def score(
        self, frame_features: torch.Tensor, context: torch.Tensor, steps: Sequence[int]
    ) -> torch.Tensor:
        """``(F(s_i) - F(s_0)) . context`` for each step ``i`` (elementwise products and a sum,
        so bf16 autocast cannot round the small feature differences)."""
        index = steps_tensor(steps, len(frame_features), frame_features.device)
        delta = frame_features[index].float() - frame_features[:1].float()
        return (delta * context.to(delta.device).float()).sum(-1)


# --- OpenAI TorchScript checkpoints --------------------------------------------------------------

_BLOCK_NAMES = {
    "attn.out_proj": "self_attn.out_proj",
    "ln_1": "layer_norm1",
    "ln_2": "layer_norm2",
    "mlp.c_fc": "mlp.fc1",
    "mlp.c_proj": "mlp.fc2",
}
_TOP_NAMES = {
    "visual.conv1.weight": "vision_model.embeddings.patch_embedding.weight",
    "visual.class_embedding": "vision_model.embeddings.class_embedding",
    "visual.positional_embedding": "vision_model.embeddings.position_embedding.weight",
    "visual.ln_pre.weight": "vision_model.pre_layrnorm.weight",
    "visual.ln_pre.bias": "vision_model.pre_layrnorm.bias",
    "visual.ln_post.weight": "vision_model.post_layernorm.weight",
    "visual.ln_post.bias": "vision_model.post_layernorm.bias",
    "token_embedding.weight": "text_model.embeddings.token_embedding.weight",
    "positional_embedding": "text_model.embeddings.position_embedding.weight",
    "ln_final.weight": "text_model.final_layer_norm.weight",
    "ln_final.bias": "text_model.final_layer_norm.bias",
    "logit_scale": "logit_scale",
}
_TRANSPOSED = {
    "visual.proj": "visual_projection.weight",
    "text_projection": "text_projection.weight",
}
# "...resblocks.3.attn.in_proj_weight" (nn.MultiheadAttention) or "...resblocks.3.ln_1.bias"
_BLOCK_KEY = re.compile(r"^(visual\.)?transformer\.resblocks\.(\d+)\.(.+)[._](weight|bias)$")
_IGNORED = {"input_resolution", "context_length", "vocab_size"}  # ints some exports carry


def _num_blocks(state: Mapping[str, torch.Tensor], prefix: str) -> int:
    """How many ``{prefix}{i}.*`` blocks ``state`` holds (``prefix`` ends with a dot)."""
    return len({k[len(prefix) :].split(".")[0] for k in state if k.startswith(prefix)})


def openai_clip_config(
    state: Mapping[str, torch.Tensor],
    vision_heads: int | None = None,
    text_heads: int | None = None,
) -> CLIPConfig:
    """A :class:`CLIPConfig` read off an OpenAI ViT state dict's tensor shapes.

    Head counts are not in the shapes; OpenAI's ``build_model`` uses ``width // 64`` for both
    towers, the default here.
    """
    if "visual.conv1.weight" not in state or "visual.proj" not in state:
        raise ValueError(
            "not an OpenAI CLIP ViT state dict (no visual.conv1.weight / "
            "visual.proj; the ResNet CLIPs are not supported)"
        )
    vision_width, _, patch, _ = state["visual.conv1.weight"].shape
    grid = round((state["visual.positional_embedding"].shape[0] - 1) ** 0.5)
    text_width = state["ln_final.weight"].shape[0]
    for width, heads, arg in (
        (vision_width, vision_heads, "vision"),
        (text_width, text_heads, "text"),
    ):
        if heads is None and width % 64:
            raise ValueError(
                f"cannot infer the {arg} head count: width {width} is not a multiple "
                f"of 64 (OpenAI's head size); pass {arg}_heads"
            )
    projection = state["text_projection"].shape[1]
    vision = {
        "hidden_size": vision_width,
        "intermediate_size": state["visual.transformer.resblocks.0.mlp.c_fc.weight"].shape[0],
        "num_hidden_layers": _num_blocks(state, "visual.transformer.resblocks."),
        "num_attention_heads": vision_heads or vision_width // 64,
        "image_size": patch * grid,
        "patch_size": patch,
        "projection_dim": projection,
        "hidden_act": "quick_gelu",
    }
    text = {
        "vocab_size": state["token_embedding.weight"].shape[0],
        "hidden_size": text_width,
        "intermediate_size": state["transformer.resblocks.0.mlp.c_fc.weight"].shape[0],
        "num_hidden_layers": _num_blocks(state, "transformer.resblocks."),
        "num_attention_heads": text_heads or text_width // 64,
        "max_position_embeddings": state["positional_embedding"].shape[0],
        "projection_dim": projection,
        "hidden_act": "quick_gelu",
    }
    return CLIPConfig(text_config=text, vision_config=vision, projection_dim=projection)


def openai_to_hf_state_dict(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """OpenAI CLIP names -> transformers ``CLIPModel`` names (float32): ``in_proj`` splits into
    q/k/v, the two projection matrices transpose (OpenAI right-multiplies, ``nn.Linear`` left)."""
    converted: dict[str, torch.Tensor] = {}
    for key, tensor in state.items():
        if key in _IGNORED:
            continue
        tensor = tensor.float()
        if key in _TOP_NAMES:
            converted[_TOP_NAMES[key]] = tensor
        elif key in _TRANSPOSED:
            converted[_TRANSPOSED[key]] = tensor.t().contiguous()
        elif match := _BLOCK_KEY.match(key):
            visual, block, name, kind = match.groups()
            prefix = f"{'vision' if visual else 'text'}_model.encoder.layers.{block}"
            if name == "attn.in_proj":
                for part, chunk in zip("qkv", tensor.chunk(3, dim=0), strict=True):
                    converted[f"{prefix}.self_attn.{part}_proj.{kind}"] = chunk.contiguous()
            elif name in _BLOCK_NAMES:
                converted[f"{prefix}.{_BLOCK_NAMES[name]}.{kind}"] = tensor
            else:
                raise ValueError(f"unexpected OpenAI CLIP key {key!r}")
        else:
            raise ValueError(f"unexpected OpenAI CLIP key {key!r}")
    return converted


def convert_openai_checkpoint(
    path: str | Path, vision_heads: int | None = None, text_heads: int | None = None
) -> CLIPModel:
    """A transformers :class:`CLIPModel` holding the weights of OpenAI's ``ViT-*.pt`` file.

    The file is TorchScript (``torch.jit.load(...).state_dict()``); a plain saved state dict is
    accepted too, as OpenAI's ``clip.load`` does. Every tensor must land in the model and every
    model weight must be filled, else this raises.
    """
    path = Path(path)
    try:
        with warnings.catch_warnings():  # torch >= 2.9 deprecates TorchScript; OpenAI ships it
            warnings.simplefilter("ignore", FutureWarning)
            state = torch.jit.load(str(path), map_location="cpu").state_dict()
    except RuntimeError:
        try:
            state = torch.load(str(path), map_location="cpu", weights_only=True)
        except Exception as error:  # not a pickle / zip archive at all
            raise ValueError(
                f"{str(path)!r} is not a CLIP checkpoint; expected {EXPECTED}"
            ) from error
        if not isinstance(state, Mapping):
            raise ValueError(f"{str(path)!r} holds no state dict; expected {EXPECTED}") from None
    model = CLIPModel(openai_clip_config(state, vision_heads, text_heads))
    missing, unexpected = model.load_state_dict(openai_to_hf_state_dict(state), strict=False)
    missing = [k for k in missing if not k.endswith("position_ids")]
    if missing or unexpected:
        raise ValueError(
            f"OpenAI CLIP conversion mismatch: missing {missing}, unexpected {unexpected}"
        )
    return model.eval()


def load(
    checkpoint: str | Path | None,
    device: str | torch.device | None = None,
    bf16: bool | None = None,
    inversions: Mapping[str, str] | None = None,
) -> ClipZestRewardModel:
    """CLIP-ZeST from a local ``CLIPModel`` directory or OpenAI ``.pt`` file.

    ``inversions`` (phrase -> inverted phrase) is merged over :data:`DEFAULT_INVERSIONS`.
    """
    path = require_checkpoint(checkpoint, "clip-zest", EXPECTED)
    if path.is_file():
        model, model_dir = convert_openai_checkpoint(path), None
    else:
        require_model_dir(path, ["clip"], "clip-zest", EXPECTED)
        model, model_dir = CLIPModel.from_pretrained(str(path), local_files_only=True), path
    device = default_device(device)
    preprocess = ImagePreprocessor.for_checkpoint(
        model_dir, model.config.vision_config.image_size, CLIP_MEAN, CLIP_STD, device
    )
    return ClipZestRewardModel(
        model, clip_tokenizer(model_dir), preprocess, device, bf16=bf16, inversions=inversions
    )
