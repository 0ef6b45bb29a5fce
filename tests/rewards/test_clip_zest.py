"""CLIP-ZeST against hand computations with the raw transformers model (tiny random CLIPs)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image
from torch import nn
from torchvision.transforms.v2 import functional as TF
from transformers import CLIPConfig, CLIPModel

from lamp_rewards.models import load_reward_model
from lamp_rewards.models.base import frames_to_tensor
from lamp_rewards.models.clip_common import CLIP_MEAN, CLIP_STD, ImagePreprocessor
from lamp_rewards.models.clip_tokenizer import (
    clip_tokenizer,
    vendored_clip_tokenizer,
    vocab_path,
)
from lamp_rewards.models.clip_zest import (
    DEFAULT_INVERSIONS,
    NEUTRAL_NEGATIVE,
    convert_openai_checkpoint,
    invert_instruction,
)

TEXT = dict(
    vocab_size=49408, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
    num_attention_heads=4, projection_dim=16,
)  # fmt: skip
VISION = dict(
    hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
    image_size=32, patch_size=8, projection_dim=16,
)  # fmt: skip
CAT_IDS = [49406, 320, 1125, 539, 320, 2368, 49407]  # OpenAI's clip.tokenize("a photo of a cat")


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = CLIPModel(CLIPConfig(text_config=TEXT, vision_config=VISION, projection_dim=16))
    path = tmp_path_factory.mktemp("clip")
    model.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    """An episode of 6 frames, not square, so resize and crop are exercised."""
    return np.random.default_rng(0).integers(0, 256, (6, 40, 48, 3), dtype=np.uint8)


def hand_pixels(frames: np.ndarray, size: int = 32) -> torch.Tensor:
    """CLIP preprocessing with torchvision: shortest side, centre crop, CLIP mean/std."""
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
    x = TF.resize(x, [size], interpolation=TF.InterpolationMode.BICUBIC, antialias=True)
    x = TF.center_crop(x.clamp(0, 255).round(), [size, size]) / 255
    return TF.normalize(x, list(CLIP_MEAN), list(CLIP_STD))


def hand_zest(model: CLIPModel, frames: np.ndarray, positive: str, negative: str) -> np.ndarray:
    with torch.no_grad():
        image = model.visual_projection(
            model.vision_model(pixel_values=hand_pixels(frames)).pooler_output
        )
        batch = vendored_clip_tokenizer()([positive, negative], padding=True, return_tensors="pt")
        text = model.text_projection(model.text_model(**batch).pooler_output)
    image, text = F.normalize(image, dim=-1), F.normalize(text, dim=-1)
    return ((image - image[0]) @ (text[0] - text[1])).numpy()


# --- tokenizer --------------------------------------------------------------------------------


def test_vendored_vocab_and_licence_ship_with_the_package():
    assert vocab_path().is_file()
    assert (vocab_path().parent / "LICENSE-bpe_simple_vocab_16e6.txt").is_file()


def test_tokenizer_matches_openai_ids(tmp_path: Path):
    tokenizer = vendored_clip_tokenizer()
    assert tokenizer("a photo of a cat")["input_ids"] == CAT_IDS
    assert len(tokenizer) == 49408
    tokenizer.save_pretrained(tmp_path)  # a checkpoint's own tokenizer files take precedence
    assert clip_tokenizer(tmp_path)("a photo of a cat")["input_ids"] == CAT_IDS
    assert clip_tokenizer(None) is tokenizer


# --- preprocessing --------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(20, 30), (64, 48), (224, 224)])
def test_preprocessing_matches_openai_pil_pipeline(shape: tuple[int, int]):
    """Up- and down-scaling agree with OpenAI's PIL transform to one grey level."""
    rng = np.random.default_rng(0)
    coarse = torch.from_numpy(rng.uniform(0, 255, (2, 3, 6, 6)).astype(np.float32))
    smooth = F.interpolate(coarse, size=shape, mode="bilinear").round().clamp(0, 255)
    frames = smooth.permute(0, 2, 3, 1).numpy().astype(np.uint8)
    expected = []
    for frame in frames:  # clip._transform: Resize(32, BICUBIC), CenterCrop(32), ToTensor, norm
        image = Image.fromarray(frame)
        width, height = image.size
        short = min(width, height)
        image = image.resize((32 * width // short, 32 * height // short), Image.BICUBIC)
        left, top = round((image.size[0] - 32) / 2), round((image.size[1] - 32) / 2)
        array = np.asarray(image.crop((left, top, left + 32, top + 32)), dtype=np.float32)
        expected.append(TF.normalize(torch.from_numpy(array / 255).permute(2, 0, 1),
                                     list(CLIP_MEAN), list(CLIP_STD)))  # fmt: skip
    pixels = ImagePreprocessor(32, CLIP_MEAN, CLIP_STD)(
        frames_to_tensor(frames, torch.device("cpu"))
    )
    assert pixels.shape == (2, 3, 32, 32)
    assert (pixels - torch.stack(expected)).abs().max() <= 1.01 / 255 / min(CLIP_STD)


# --- inversions -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("instruction", "inverted"),
    [
        ("open the drawer", "close the drawer"),
        ("close the microwave", "open the microwave"),
        ("Pick up the mug", "Put down the mug"),
        ("the drawer is opened", "the drawer is closed"),
        ("turn on the tap", "turn off the tap"),
        ("Lift the cup with your hands", "Lower the cup with your hands"),
        ("put the rubbish in the bin", "put the rubbish out of the bin"),
        ("reach for the mug", NEUTRAL_NEGATIVE),
    ],
)
def test_inversion_table(instruction: str, inverted: str):
    assert invert_instruction(instruction) == inverted


def test_inversions_override_and_extend_the_table():
    custom = {"reach for": "move away from", "open": "shut"}
    assert invert_instruction("reach for the mug", custom) == "move away from the mug"
    assert invert_instruction("open the drawer", custom) == "shut the drawer"
    assert DEFAULT_INVERSIONS["open"] == "close"  # the built-in table is left alone


# --- the reward -------------------------------------------------------------------------------


def test_zest_equals_hand_computation(clip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model("clip-zest", str(clip_dir), device="cpu", bf16=False)
    assert reward_model.name == "clip-zest" and reward_model.text_dim == 16
    raw = CLIPModel.from_pretrained(clip_dir, local_files_only=True).eval()

    rewards = reward_model.score_episode(frames, "open the drawer")
    expected = hand_zest(raw, frames, "open the drawer", "close the drawer")
    assert rewards.dtype == np.float32 and rewards.shape == (len(frames),)
    np.testing.assert_allclose(rewards, expected, atol=1e-6, rtol=1e-5)
    assert rewards[0] == 0.0
    assert np.abs(rewards[1:]).min() > 1e-5  # not identically zero (the reference's bug)

    custom = reward_model.score_episode(frames, "open the drawer", negative="a red block")
    np.testing.assert_allclose(
        custom, hand_zest(raw, frames, "open the drawer", "a red block"), atol=1e-6, rtol=1e-5
    )
    assert not np.allclose(custom, rewards)


def test_per_step_scoring_matches_the_episode(clip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model("clip-zest", clip_dir, device="cpu", bf16=False)
    context = reward_model.instruction_context("pick up the mug")
    features = torch.cat([reward_model.encode_frames(frame) for frame in frames])
    per_step = [float(reward_model.score(features[: t + 1], context, [t])[0]) for t in range(6)]
    episode = reward_model.score_episode(frames, "pick up the mug")
    np.testing.assert_allclose(per_step, episode, atol=1e-6)
    with pytest.raises(IndexError):
        reward_model.score(features[:2], context, [2])


def test_negative_equal_to_the_instruction_is_refused(clip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model("clip-zest", clip_dir, device="cpu", bf16=False)
    with pytest.raises(ValueError, match="identically zero"):
        reward_model.score_episode(frames, "open the drawer", negative="Open the drawer")


def test_load_time_inversions_and_bf16(clip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model(
        "clip-zest", clip_dir, bf16=True, inversions={"reach for": "leave"}
    )
    assert reward_model.invert("reach for the mug") == "leave the mug"
    rewards = reward_model.score_episode(frames, "reach for the mug")  # bf16 autocast
    assert rewards.shape == (6,) and np.isfinite(rewards).all() and rewards[0] == 0.0


# --- checkpoints and errors -------------------------------------------------------------------


def test_missing_or_wrong_checkpoints_say_what_is_expected(tmp_path: Path):
    with pytest.raises(ValueError, match="CLIPModel directory.*ViT-B-32.pt"):
        load_reward_model("clip-zest", None)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_reward_model("clip-zest", tmp_path / "nope")
    with pytest.raises(ValueError, match="no config.json"):
        load_reward_model("clip-zest", tmp_path)
    (tmp_path / "ViT-B-32.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="is not a CLIP checkpoint"):
        load_reward_model("clip-zest", tmp_path / "ViT-B-32.pt")
    (tmp_path / "config.json").write_text('{"model_type": "xclip"}')
    with pytest.raises(ValueError, match="'xclip' model"):
        load_reward_model("clip-zest", tmp_path)


# --- OpenAI TorchScript conversion ------------------------------------------------------------


def openai_state_dict(width: int, layers: int = 2, embed: int = 16, vocab: int = 49408) -> dict:
    """Random tensors under the key names and shapes of OpenAI's CLIP ``model.py`` (ViT)."""
    gen = torch.Generator().manual_seed(0)

    def rand(*shape: int, scale: float = 0.1) -> torch.Tensor:
        return torch.randn(*shape, generator=gen) * scale

    state = {
        "visual.class_embedding": rand(width),
        "visual.positional_embedding": rand(17, width),  # (32 / 8) ** 2 patches + class
        "visual.conv1.weight": rand(width, 3, 8, 8),
        "visual.proj": rand(width, embed),
        "token_embedding.weight": rand(vocab, width),
        "positional_embedding": rand(77, width),
        "text_projection": rand(width, embed),
        "logit_scale": torch.tensor(4.6052),
    }
    for tower in ("visual.", ""):
        for norm in ["ln_pre", "ln_post"] if tower else ["ln_final"]:
            state[f"{tower}{norm}.weight"] = 1 + rand(width)
            state[f"{tower}{norm}.bias"] = rand(width)
        for i in range(layers):
            block = f"{tower}transformer.resblocks.{i}"
            state |= {
                f"{block}.attn.in_proj_weight": rand(3 * width, width),
                f"{block}.attn.in_proj_bias": rand(3 * width),
                f"{block}.attn.out_proj.weight": rand(width, width),
                f"{block}.attn.out_proj.bias": rand(width),
                f"{block}.ln_1.weight": 1 + rand(width),
                f"{block}.ln_1.bias": rand(width),
                f"{block}.mlp.c_fc.weight": rand(4 * width, width),
                f"{block}.mlp.c_fc.bias": rand(4 * width),
                f"{block}.mlp.c_proj.weight": rand(width, 4 * width),
                f"{block}.mlp.c_proj.bias": rand(width),
                f"{block}.ln_2.weight": 1 + rand(width),
                f"{block}.ln_2.bias": rand(width),
            }
    return state


def save_torchscript(state: dict, path: Path) -> Path:
    """A scripted module whose ``state_dict()`` is ``state`` (fp16, as OpenAI ships it)."""
    root = nn.Module()
    for key, value in state.items():
        *parents, leaf = key.split(".")
        module = root
        for name in parents:
            if name not in module._modules:
                module.add_module(name, nn.Module())
            module = module._modules[name]
        module.register_parameter(leaf, nn.Parameter(value.half(), requires_grad=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        torch.jit.script(root).save(str(path))
    return path


def openai_transformer(state: dict, x: torch.Tensor, prefix: str, heads: int, mask=None):
    """OpenAI's ``Transformer``: pre-LN residual attention + QuickGELU MLP blocks."""
    layers = sum(k.startswith(prefix) and k.endswith(".ln_1.weight") for k in state)
    for i in range(layers):
        p = f"{prefix}{i}."

        def ln(name: str, h: torch.Tensor, p: str = p) -> torch.Tensor:
            return F.layer_norm(
                h, h.shape[-1:], state[p + name + ".weight"], state[p + name + ".bias"]
            )

        h = ln("ln_1", x).transpose(0, 1)  # nn.MultiheadAttention is sequence-first
        attn, _ = F.multi_head_attention_forward(
            h, h, h, x.shape[-1], heads, state[p + "attn.in_proj_weight"],
            state[p + "attn.in_proj_bias"], None, None, False, 0.0,
            state[p + "attn.out_proj.weight"], state[p + "attn.out_proj.bias"],
            need_weights=False, attn_mask=mask,
        )  # fmt: skip
        x = x + attn.transpose(0, 1)
        h = F.linear(ln("ln_2", x), state[p + "mlp.c_fc.weight"], state[p + "mlp.c_fc.bias"])
        x = x + F.linear(h * torch.sigmoid(1.702 * h), state[p + "mlp.c_proj.weight"],
                         state[p + "mlp.c_proj.bias"])  # fmt: skip
    return x


def openai_encode(state: dict, pixels: torch.Tensor, ids: torch.Tensor, heads: int):
    """OpenAI's ``encode_image`` and ``encode_text``, written from its ``model.py``."""
    s = {k: v.float() for k, v in state.items()}
    width = s["visual.conv1.weight"].shape[0]
    x = F.conv2d(pixels, s["visual.conv1.weight"], stride=8).flatten(2).transpose(1, 2)
    x = torch.cat([s["visual.class_embedding"].expand(len(x), 1, width), x], dim=1)
    x = F.layer_norm(x + s["visual.positional_embedding"], (width,), s["visual.ln_pre.weight"],
                     s["visual.ln_pre.bias"])  # fmt: skip
    x = openai_transformer(s, x, "visual.transformer.resblocks.", heads)
    x = F.layer_norm(x[:, 0], (width,), s["visual.ln_post.weight"], s["visual.ln_post.bias"])
    image = x @ s["visual.proj"]

    t = s["token_embedding.weight"][ids] + s["positional_embedding"]
    mask = torch.full((77, 77), float("-inf")).triu(1)
    t = openai_transformer(s, t, "transformer.resblocks.", heads, mask)
    t = F.layer_norm(t, (width,), s["ln_final.weight"], s["ln_final.bias"])
    text = t[torch.arange(len(t)), ids.argmax(dim=-1)] @ s["text_projection"]
    return image, text


def test_openai_torchscript_conversion_is_exact(tmp_path: Path):
    state = openai_state_dict(width=32)
    path = save_torchscript(state, tmp_path / "ViT-tiny.pt")
    with pytest.raises(ValueError, match="pass vision_heads"):  # 32 wide: heads not inferable
        convert_openai_checkpoint(path)
    model = convert_openai_checkpoint(path, vision_heads=4, text_heads=4)
    half = {k: v.half().float() for k, v in state.items()}  # what the fp16 file holds

    # every tensor in the right place
    converted = model.state_dict()
    for part, rows in zip(
        "qkv", half["transformer.resblocks.1.attn.in_proj_weight"].chunk(3), strict=True
    ):
        assert torch.equal(
            converted[f"text_model.encoder.layers.1.self_attn.{part}_proj.weight"], rows
        )
    assert torch.equal(converted["visual_projection.weight"], half["visual.proj"].t())
    assert torch.equal(converted["text_projection.weight"], half["text_projection"].t())
    assert torch.equal(converted["vision_model.pre_layrnorm.bias"], half["visual.ln_pre.bias"])
    assert torch.equal(
        converted["vision_model.encoder.layers.0.mlp.fc2.bias"],
        half["visual.transformer.resblocks.0.mlp.c_proj.bias"],
    )
    assert model.config.vision_config.image_size == 32 and model.config.projection_dim == 16

    # and the embeddings equal OpenAI's forward
    pixels = torch.randn(3, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    texts = ["a photo of a cat", "open the drawer", "pick up the red mug"]
    tokens = vendored_clip_tokenizer()(texts)["input_ids"]
    ids = torch.zeros(len(texts), 77, dtype=torch.long)  # clip.tokenize pads with 0 to 77
    for row, seq in zip(ids, tokens, strict=True):
        row[: len(seq)] = torch.tensor(seq)
    expected_image, expected_text = openai_encode(half, pixels, ids, heads=4)
    with torch.no_grad():
        image = model.visual_projection(model.vision_model(pixel_values=pixels).pooler_output)
        batch = vendored_clip_tokenizer()(texts, padding=True, return_tensors="pt")
        text = model.text_projection(model.text_model(**batch).pooler_output)
    torch.testing.assert_close(image, expected_image, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(text, expected_text, atol=1e-5, rtol=1e-4)


def test_openai_checkpoint_loads_through_the_registry(tmp_path: Path, frames: np.ndarray):
    path = save_torchscript(openai_state_dict(width=64, layers=1), tmp_path / "ViT-B-32.pt")
    reward_model = load_reward_model("clip-zest", path, device="cpu", bf16=False)
    assert reward_model.model.config.text_config.num_attention_heads == 1  # width // 64
    rewards = reward_model.score_episode(frames, "open the drawer")
    assert rewards[0] == 0.0 and np.abs(rewards[1:]).min() > 0
