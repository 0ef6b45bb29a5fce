"""Tests of the visual domain randomization: textures, bank, looks and pybullet rendering."""

from __future__ import annotations

import gc
import hashlib
import itertools
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from PIL import Image

from lamp_envs.randomization import (
    DEFAULT_LOOK,
    SURFACES,
    TEXTURE_KINDS,
    LookSampler,
    SceneLook,
    TextureBank,
    fixed_environments,
    procedural_texture,
)
from lamp_envs.sim import box_mesh

# ------------------------------------------------------------------ procedural textures


@pytest.mark.parametrize("kind", TEXTURE_KINDS)
def test_procedural_texture_is_deterministic_and_seed_dependent(kind):
    a, b = procedural_texture(kind, 3), procedural_texture(kind, 3)
    assert a.dtype == np.uint8 and a.shape == (128, 128, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, procedural_texture(kind, 4))
    assert procedural_texture(kind, 3, size=32).shape == (32, 32, 3)


def test_kinds_give_distinct_non_constant_images():
    images = {kind: procedural_texture(kind, seed) for kind in TEXTURE_KINDS for seed in range(4)}
    for img in images.values():
        assert img.reshape(-1, 3).std(axis=0).max() > 5  # visibly textured, not a flat colour
    for a, b in itertools.combinations(images.values(), 2):
        assert np.abs(a.astype(int) - b).mean() > 5


def test_unknown_kind_and_bad_seed_raise():
    with pytest.raises(ValueError, match="unknown texture kind 'marble'; valid: .*wood"):
        procedural_texture("marble", 0)
    with pytest.raises(ValueError, match="seed"):
        procedural_texture("wood", -1)


# ------------------------------------------------------------------ texture bank


@pytest.fixture
def image_dir(tmp_path: Path) -> Path:
    """Three images of different formats and shapes, plus a file that must be ignored."""
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for name, shape in [("a.png", (40, 60)), ("b.JPG", (90, 30)), ("c.bmp", (16, 16))]:
        Image.fromarray(rng.integers(0, 256, (*shape, 3), dtype=np.uint8)).save(folder / name)
    (folder / "notes.txt").write_text("not an image")
    return folder


def test_bank_length_and_images(image_dir):
    assert len(TextureBank()) == 120
    bank = TextureBank(n_procedural=6, image_dir=image_dir, size=32)
    assert len(bank) == 9
    assert [bank.kind(i) for i in range(len(bank))] == [*TEXTURE_KINDS, "image", "image", "image"]
    for i in range(len(bank)):
        assert bank.image(i).shape == (32, 32, 3) and bank.image(i).dtype == np.uint8
    with pytest.raises(IndexError):
        bank.image(9)
    assert len(TextureBank(n_procedural=0, image_dir=image_dir)) == 3


def test_bank_png_files_round_trip(image_dir, tmp_path):
    cache = tmp_path / "cache"
    bank = TextureBank(n_procedural=4, image_dir=image_dir, size=32, cache_dir=cache)
    for i in range(len(bank)):
        path = bank.path(i)
        assert path.endswith(".png") and bank.path(i) == path
        np.testing.assert_array_equal(np.asarray(Image.open(path)), bank.image(i))
    # A second bank (another process in practice) reuses the same files; no temp files remain.
    other = TextureBank(n_procedural=4, image_dir=image_dir, size=32, cache_dir=cache)
    assert [other.path(i) for i in range(len(other))] == [bank.path(i) for i in range(len(bank))]
    assert sorted(f.suffix for f in cache.iterdir()) == [".png"] * len(bank)


def test_default_cache_dir_is_removed_with_the_bank():
    bank = TextureBank(n_procedural=2)
    folder = Path(bank.path(0)).parent
    assert folder.is_dir()
    del bank
    gc.collect()
    assert not folder.exists()


def test_pickled_bank_gets_its_own_folder():
    bank = TextureBank(n_procedural=3)
    copy = pickle.loads(pickle.dumps(bank))
    assert copy.cache_dir != bank.cache_dir and len(copy) == 3
    np.testing.assert_array_equal(np.asarray(Image.open(copy.path(2))), bank.image(2))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_forked_child_does_not_delete_parent_folder():
    bank = TextureBank(n_procedural=2)
    folder = Path(bank.path(0)).parent
    pid = os.fork()
    if pid == 0:  # child: drop the inherited bank, as a vector-env worker closing its env would
        del bank
        gc.collect()
        os._exit(0)
    os.waitpid(pid, 0)
    assert folder.is_dir()


def test_bank_depends_on_seed_only():
    a, b, c = TextureBank(seed=1), TextureBank(seed=1), TextureBank(seed=2)
    for i in (0, 7, 119):
        np.testing.assert_array_equal(a.image(i), b.image(i))
        assert not np.array_equal(a.image(i), c.image(i))


def test_bank_is_identical_in_another_process():
    code = ("import hashlib; from lamp_envs.randomization import TextureBank; b = TextureBank(); "
            "print(hashlib.sha1(b''.join(b.image(i).tobytes() for i in (0, 5, 64))).hexdigest())")
    env = {**os.environ, "PYTHONHASHSEED": "12345",
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()[-1]
    bank = TextureBank()
    assert out == hashlib.sha1(b"".join(bank.image(i).tobytes() for i in (0, 5, 64))).hexdigest()


def test_the_bank_makes_a_texture_only_when_it_is_first_asked_for(monkeypatch, tmp_path):
    made = []
    real = procedural_texture

    def counting(kind: str, seed: int, size: int = 128) -> np.ndarray:
        made.append((kind, seed))
        return real(kind, seed, size)

    monkeypatch.setattr("lamp_envs.randomization.procedural_texture", counting)
    bank = TextureBank(cache_dir=tmp_path)
    assert made == [] and list(tmp_path.iterdir()) == []
    bank.path(3)
    bank.path(3)
    bank.image(3)
    assert made == [(bank.kind(3), bank.texture_seed(3))]
    assert [f.suffix for f in tmp_path.iterdir()] == [".png"]


def _bad_folders(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "empty").mkdir()
    (tmp_path / "text_only").mkdir()
    (tmp_path / "text_only" / "a.txt").write_text("x")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "fake.png").write_bytes(b"definitely not a png")
    (tmp_path / "a_file.png").write_bytes(b"")
    return {name: tmp_path / name for name in ("missing", "empty", "text_only", "broken")} | {
        "file": tmp_path / "a_file.png"}


@pytest.mark.parametrize("case", ["missing", "file", "empty", "text_only", "broken"])
def test_bad_image_dir_raises_helpful_error(tmp_path, case):
    folder = _bad_folders(tmp_path)[case]
    with pytest.raises(ValueError) as err:
        TextureBank(n_procedural=2, image_dir=folder)
    message = str(err.value)
    assert str(folder) in message or str(folder.parent) in message
    assert ".png" in message and ".jpg" in message


# ------------------------------------------------------------------ looks


def test_scene_look():
    assert DEFAULT_LOOK.is_default and not SceneLook(0, None, None).is_default
    with pytest.raises(AttributeError):
        DEFAULT_LOOK.table = 1  # frozen


def test_fixed_environments_are_deterministic_distinct_and_valid():
    envs = fixed_environments(120, 96, seed=0)
    assert envs == fixed_environments(120, 96, seed=0) != fixed_environments(120, 96, seed=1)
    assert len(envs) == 96 == len(set(envs))
    for look in envs:
        assert all(0 <= getattr(look, s) < 120 for s in SURFACES)
    assert len(set(fixed_environments(2, 8))) == 8  # every combination
    with pytest.raises(ValueError):
        fixed_environments(2, 9)


def test_look_sampler_frequencies():
    sampler = LookSampler(TextureBank(n_procedural=12), seed=0)
    assert len(sampler.environments) == 96
    rng = np.random.default_rng(0)
    samples = [sampler.sample(rng) for _ in range(5000)]
    ks = np.array([k for k, _ in samples])
    assert abs(np.mean(ks == -1) - 0.2) < 0.03
    assert set(ks[ks >= 0]) <= set(range(96)) and len(set(ks[ks >= 0])) > 90
    for k, look in samples:
        assert look == (DEFAULT_LOOK if k == -1 else sampler.environments[k])


@pytest.mark.parametrize("kwargs", [{"default_probability": -0.1}, {"default_probability": 1.5},
                                    {"n_environments": 0}])
def test_look_sampler_validates(kwargs):
    with pytest.raises(ValueError):
        LookSampler(TextureBank(n_procedural=4), **kwargs)


# ------------------------------------------------------------------ pybullet rendering


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _render_textured(client: int, shape: dict, texture_path: str, eye=(0.0, -1.2, 1.2)):
    """Render one textured body with TinyRenderer; returns (rgb, mask of the body's pixels)."""
    p.resetSimulation(physicsClientId=client)
    visual = p.createVisualShape(rgbaColor=[1, 1, 1, 1], physicsClientId=client, **shape)
    body = p.createMultiBody(0, -1, visual, [0, 0, 0], physicsClientId=client)
    tid = p.loadTexture(texture_path, physicsClientId=client)
    p.changeVisualShape(body, -1, textureUniqueId=tid, physicsClientId=client)
    up = (0, 1, 0) if eye[:2] == (0, 0) else (0, 0, 1)
    view = p.computeViewMatrix(eye, [0, 0, 0], up, physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(30, 1, 0.01, 10, physicsClientId=client)
    w, h, rgb, _, seg = p.getCameraImage(64, 64, view, proj, renderer=p.ER_TINY_RENDERER,
                                         lightDirection=list(eye), physicsClientId=client)
    rgb = np.reshape(rgb, (h, w, 4))[..., :3].astype(int)
    return rgb, np.reshape(seg, (h, w)) == body


@pytest.mark.parametrize("shape", [
    {"shapeType": p.GEOM_BOX, "halfExtents": [0.3, 0.2, 0.1]},
    {"shapeType": p.GEOM_MESH, **box_mesh((0.3, 0.2, 0.1), texture_size=0.6)},
], ids=["geom_box", "box_mesh"])
def test_pybullet_renders_bank_textures(client, shape):
    bank = TextureBank(n_procedural=6, size=64)
    a, mask = _render_textured(client, shape, bank.path(4))  # wood
    b, _ = _render_textured(client, shape, bank.path(3))  # tiles
    assert mask.sum() > 200
    assert np.abs(a - b)[mask].mean() > 10


def _centre_spans(rgb: np.ndarray, mask: np.ndarray) -> tuple[int, int]:
    """Change of red left-to-right along the middle row, and of green top-to-bottom along the
    middle column, of the body's pixels."""
    ys, xs = np.nonzero(mask)
    cy, cx = int(ys.mean()), int(xs.mean())
    row, col = rgb[cy, xs[ys == cy]], rgb[ys[xs == cx], cx]
    return int(row[-2, 0] - row[1, 0]), int(col[-2, 1] - col[1, 1])


def test_box_mesh_maps_whole_texture_upright(client, tmp_path):
    """On a UV-probe texture (red = u, green = image row), the top face of a box_mesh shows the
    whole texture, upright and unmirrored; GEOM_BOX shows only a small atlas cell of it."""
    ramp = np.linspace(0, 255, 64).astype(np.uint8)
    probe = np.stack(np.broadcast_arrays(ramp[None, :], ramp[:, None], np.uint8(0)), axis=-1)
    Image.fromarray(probe).save(tmp_path / "probe.png")
    top = (0.0, 0.0, 4.0)
    mesh = {"shapeType": p.GEOM_MESH, **box_mesh((0.2, 0.2, 0.02), texture_size=0.4)}
    red, green = _centre_spans(*_render_textured(client, mesh, str(tmp_path / "probe.png"), top))
    assert red > 200 and green > 200
    box = {"shapeType": p.GEOM_BOX, "halfExtents": [0.2, 0.2, 0.02]}
    red, green = _centre_spans(*_render_textured(client, box, str(tmp_path / "probe.png"), top))
    assert 0 < abs(red) < 100 and 0 < abs(green) < 100  # (its top cell is also flipped)
