"""Object library: classes, determinism, geometry bounds, graspability, spawning, ShapeNet."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet
import pytest
import trimesh

from lamp_envs import objects
from lamp_envs.objects import OBJECT_CLASSES, ObjectInstance, ObjectLibrary, shapenet, spawn_object

GRIPPER_OPENING = 0.08
FINGERTIP_DEPTH = 0.01  # fingertips reach this far below the grasp point


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return ObjectLibrary()


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LAMP_ENVS_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture
def client():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(cid)


def _digest(lib: ObjectLibrary) -> str:
    h = hashlib.sha256()
    for inst in lib.instances():
        h.update(inst.key.encode())
        h.update(np.round(inst.visual.vertices, 9).tobytes())
        h.update(np.round(np.array(inst.rgba + inst.grasp_point + (inst.mass,)), 9).tobytes())
    return h.hexdigest()


def test_all_classes_present_with_distinct_instances(library: ObjectLibrary) -> None:
    assert tuple(sorted(OBJECT_CLASSES)) == OBJECT_CLASSES
    assert set(OBJECT_CLASSES) == {"bag", "bowl", "cap", "earphone", "faucet", "jar", "knife",
                                   "laptop", "mug", "pot", "telephone"}
    assert library.classes == list(OBJECT_CLASSES)
    keys = [inst.key for inst in library.instances()]
    assert len(keys) == len(set(keys)) == 6 * len(OBJECT_CLASSES)
    for name in OBJECT_CLASSES:
        instances = library.instances(name)
        assert len(instances) == 6 and all(i.class_name == name for i in instances)
        extents = {tuple(np.round(i.visual.extents, 4)) for i in instances}
        assert len(extents) == 6, f"{name} instances are not all different"


def test_library_is_deterministic_under_seed() -> None:
    a = ObjectLibrary(["mug", "pot"], instances_per_class=2, seed=5)
    b = ObjectLibrary(["pot", "mug"], instances_per_class=2, seed=5)
    c = ObjectLibrary(["mug", "pot"], instances_per_class=2, seed=6)
    assert _digest(a) == _digest(b) != _digest(c)


def test_library_is_the_same_in_another_process() -> None:
    code = ("import hashlib, numpy as np; from lamp_envs.objects import ObjectLibrary; "
            "print(hashlib.sha256(b''.join(np.round(i.visual.vertices, 9).tobytes() for i in "
            "ObjectLibrary(['jar'], 2, seed=1).instances())).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, PYTHONHASHSEED="123",
                                  PYTHONPATH=str(Path(__file__).parents[2])))
    here = ObjectLibrary(["jar"], 2, seed=1).instances()
    expected = hashlib.sha256(b"".join(np.round(i.visual.vertices, 9).tobytes() for i in here))
    assert out.stdout.strip().splitlines()[-1] == expected.hexdigest()


def test_collision_parts_convex_and_visual_low_poly(library: ObjectLibrary) -> None:
    for inst in library.instances():
        assert inst.collision_parts
        assert all(p.is_convex and p.volume > 0 for p in inst.collision_parts), inst.key
        assert 12 <= len(inst.visual.faces) <= objects.MAX_VISUAL_FACES, inst.key


def test_sizes_mass_colour_in_range(library: ObjectLibrary) -> None:
    for inst in library.instances():
        lo, hi = inst.visual.bounds
        assert abs(lo[2]) < 1e-9, inst.key  # bottom at z=0
        assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9), inst.key  # centred in xy
        parts_lo = np.min([p.bounds[0] for p in inst.collision_parts], axis=0)
        assert np.allclose(parts_lo[2], 0.0, atol=1e-9)
        footprint, height = max(hi[0] - lo[0], hi[1] - lo[1]), hi[2] - lo[2]
        assert 0.055 <= footprint <= 0.17, (inst.key, footprint)
        assert 0.025 <= height <= 0.15, (inst.key, height)
        assert 0.05 <= inst.mass <= 0.3
        assert len(inst.rgba) == 4 and all(0.0 <= c <= 1.0 for c in inst.rgba)


def _grasp_region_points(inst: ObjectInstance, radius: float) -> np.ndarray:
    """Surface points a top-down grasp at grasp_point can touch: within the open fingers' reach
    horizontally and above the fingertips. (Their xy shadow equals that of the solid region.)"""
    g = np.array(inst.grasp_point)
    points = []
    for part in inst.collision_parts:
        sample, _ = trimesh.sample.sample_surface(part, int(max(300, part.area * 1e6)), seed=0)
        points += [sample, part.vertices]
    p = np.vstack(points)
    near = np.linalg.norm(p[:, :2] - g[:2], axis=1) <= radius
    return p[near & (p[:, 2] >= g[2] - FINGERTIP_DEPTH)]


def test_grasp_feature_fits_gripper_at_any_yaw(library: ObjectLibrary) -> None:
    directions = np.linspace(0.0, np.pi, 24, endpoint=False)
    for inst in library.instances():
        g = np.array(inst.grasp_point)
        assert 0.0 < g[2] <= inst.visual.bounds[1][2], inst.key
        # Everything the open gripper (plus finger pads) could hit above the fingertips...
        region = _grasp_region_points(inst, GRIPPER_OPENING / 2 + 0.01)
        assert len(region), inst.key
        assert np.any(np.abs(region[:, 2] - g[2]) < 0.003), f"{inst.key}: no feature at grasp z"
        widths = [np.ptp(region[:, :2] @ (np.cos(a), np.sin(a))) for a in directions]
        # ...is one feature 1.5-5 cm across in every direction, centred on the grasp point.
        assert min(widths) >= 0.015 and max(widths) <= 0.05, (inst.key, min(widths), max(widths))
        assert np.linalg.norm(region[:, :2].mean(axis=0) - g[:2]) < 0.01, inst.key


def _plane(cid: int) -> None:
    shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=cid)
    pybullet.createMultiBody(0, shape, physicsClientId=cid)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=cid)


def test_spawned_objects_rest_on_a_plane(library: ObjectLibrary, client: int) -> None:
    _plane(client)
    cache: dict = {}
    rng = np.random.default_rng(0)
    bodies = {}
    for i, name in enumerate(OBJECT_CLASSES):
        inst = library.instances(name)[i % 6]
        yaw = pybullet.getQuaternionFromEuler((0, 0, rng.uniform(0, 2 * np.pi)))
        bodies[inst.key] = spawn_object(client, inst, ((i % 4) * 0.3, (i // 4) * 0.3, 0.002),
                                        yaw, cache)
    start = {k: pybullet.getBasePositionAndOrientation(b, physicsClientId=client)
             for k, b in bodies.items()}
    for _ in range(100):
        pybullet.stepSimulation(physicsClientId=client)
    for key, body in bodies.items():
        pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
        lin, ang = pybullet.getBaseVelocity(body, physicsClientId=client)
        aabb_lo = pybullet.getAABB(body, physicsClientId=client)[0]
        assert aabb_lo[2] > -0.01, f"{key} sank into the plane"
        assert np.linalg.norm(np.subtract(pos, start[key][0])) < 0.01, f"{key} moved"
        up = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)[:, 2]
        assert up[2] > np.cos(np.radians(10)), f"{key} tipped over"
        assert np.linalg.norm(lin) < 0.05 and np.linalg.norm(ang) < 0.5, f"{key} not at rest"
        assert pybullet.getDynamicsInfo(body, -1, physicsClientId=client)[1] == pytest.approx(1.0)


def test_spawn_places_object_frame_and_uses_given_client(library: ObjectLibrary) -> None:
    other = pybullet.connect(pybullet.DIRECT)
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        inst = library.instances("jar")[0]
        body = spawn_object(cid, inst, (0.1, -0.2, 0.3), (0, 0, 0, 1), {})
        lo, hi = pybullet.getAABB(body, physicsClientId=cid)
        assert lo[2] == pytest.approx(0.3, abs=0.005)
        assert (lo[0] + hi[0]) / 2 == pytest.approx(0.1, abs=0.005)
        assert pybullet.getNumBodies(physicsClientId=cid) == 1
        assert pybullet.getNumBodies(physicsClientId=other) == 0
        mass = pybullet.getDynamicsInfo(body, -1, physicsClientId=cid)[0]
        assert mass == pytest.approx(inst.mass)
    finally:
        pybullet.disconnect(cid)
        pybullet.disconnect(other)


def test_respawning_reuses_shapes(library: ObjectLibrary, client: int) -> None:
    cache: dict = {}
    inst = library.instances("mug")[0]
    first = spawn_object(client, inst, (0, 0, 0), (0, 0, 0, 1), cache)
    pybullet.removeBody(first, physicsClientId=client)
    probe = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.01,
                                          physicsClientId=client)
    for _ in range(200):
        body = spawn_object(client, inst, (0, 0, 0), (0, 0, 0, 1), cache)
        pybullet.removeBody(body, physicsClientId=client)
    assert len(cache) == 1
    # No shape was created in between: the next shape id follows the probe directly.
    after = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.01,
                                          physicsClientId=client)
    assert after == probe + 1


def test_sample_is_class_uniform_and_distinct() -> None:
    lib = ObjectLibrary(["knife", "mug", "pot"], instances_per_class=2)
    rng = np.random.default_rng(0)
    picks = lib.sample(rng, 6)
    assert len({p.key for p in picks}) == 6
    counts = {name: 0 for name in lib.classes}
    for _ in range(600):
        counts[lib.sample(rng, 1)[0].class_name] += 1
    assert all(150 < n < 250 for n in counts.values()), counts
    assert lib.sample(rng, 0) == []
    with pytest.raises(ValueError, match="distinct"):
        lib.sample(rng, 7)


def test_unknown_class_raises_naming_valid_ones() -> None:
    with pytest.raises(ValueError, match="unicorn.*valid: bag, bowl"):
        ObjectLibrary(["mug", "unicorn"])
    with pytest.raises(ValueError, match="telephone"):
        ObjectLibrary(instances_per_class=1).instances("unicorn")


def _save_model(root: Path, synset: str, model: str, mesh: trimesh.Trimesh) -> Path:
    path = root / synset / model / "models" / "model_normalized.obj"
    path.parent.mkdir(parents=True)
    mesh.export(path)
    return path


def test_bad_shapenet_folder_raises_with_expected_layout(tmp_path: Path) -> None:
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "empty").mkdir()
    (tmp_path / "flat" / "03797390").mkdir(parents=True)
    (tmp_path / "flat" / "03797390" / "model_normalized.obj").write_text("v 0 0 0\n")
    broken = tmp_path / "broken" / "03797390" / "m" / "models" / "model_normalized.obj"
    broken.parent.mkdir(parents=True)
    broken.write_bytes(b"\x00\xff not an obj \x00")
    for bad in ("missing", "a_file", "empty", "flat", "broken"):
        with pytest.raises(ValueError, match="synset id>/<model id>/models/model_normalized.obj"):
            ObjectLibrary(["mug"], 1, shapenet_dir=tmp_path / bad)


def test_shapenet_folder_adds_mugs_and_refuses_unknown_synsets(tmp_path: Path) -> None:
    # ShapeNet is y-up: a cylinder along y is a standing mug.
    cup = trimesh.creation.cylinder(0.4, 0.9, sections=24)
    cup.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    _save_model(tmp_path, "03797390", "xyz", cup)
    _save_model(tmp_path, "02880940", "ball", trimesh.creation.icosphere(4, 0.5))  # a "bowl"
    lib = ObjectLibrary(instances_per_class=1, shapenet_dir=tmp_path)
    mug = next(i for i in lib.instances("mug") if i.key == "shapenet/03797390/xyz")
    assert mug.class_name == "mug"
    lo, hi = mug.visual.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-9)
    assert hi[2] == pytest.approx(objects.SHAPENET_SIZE, rel=1e-3)  # tallest side is the axis
    assert mug.grasp_point == pytest.approx((0.0, 0.0, hi[2]), abs=1e-6)
    ball = next(i for i in lib.instances("bowl") if i.key == "shapenet/02880940/ball")
    assert len(ball.visual.faces) <= objects.MAX_VISUAL_FACES * 1.1  # decimated from 5120
    assert all(p.is_convex for p in mug.collision_parts + ball.collision_parts)
    only_mugs = ObjectLibrary(["mug"], 1, shapenet_dir=tmp_path)
    assert [i.key for i in only_mugs.instances()] == ["mug/0", "shapenet/03797390/xyz"]
    # A synset outside the 11 classes: no prompt style could name it, so it fails at build.
    _save_model(tmp_path, "12345678", "thing", trimesh.creation.icosphere(2, 0.5))
    with pytest.raises(ValueError, match=r"synsets \['12345678'\] are not among the 11"):
        ObjectLibrary(instances_per_class=1, shapenet_dir=tmp_path)


def _u_shape() -> trimesh.Trimesh:
    """A concave staple: its convex hull is about twice its volume."""
    bars = [trimesh.creation.box((1.0, 0.15, 0.15))]
    for x in (-0.425, 0.425):
        bars.append(trimesh.creation.box((0.15, 0.15, 1.0)).apply_translation((x, 0.0, 0.425)))
    return trimesh.util.concatenate(bars)


@pytest.mark.parametrize("force_vhacd", [False, True])
def test_concave_shapenet_model_is_decomposed_once(tmp_path: Path, force_vhacd: bool,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    if force_vhacd:
        monkeypatch.setattr(shapenet, "_decompose_coacd", _raise)
    _save_model(tmp_path, "03624134", "u", _u_shape())
    knife = next(i for i in ObjectLibrary(["knife"], 1, shapenet_dir=tmp_path).instances()
                 if i.key.startswith("shapenet"))
    assert len(knife.collision_parts) >= 2 and all(p.is_convex for p in knife.collision_parts)
    # The pieces follow the staple instead of filling its gap as one hull would.
    volume = sum(p.volume for p in knife.collision_parts)
    assert volume < 0.85 * knife.visual.convex_hull.volume
    monkeypatch.setattr(shapenet, "_decompose", _raise)  # the second load must hit the cache
    again = next(i for i in ObjectLibrary(["knife"], 1, shapenet_dir=tmp_path).instances()
                 if i.key.startswith("shapenet"))
    assert len(again.collision_parts) == len(knife.collision_parts)
    assert list((tmp_path / "cache" / "shapenet").glob("*.npz"))


def _raise(*_args, **_kwargs):
    raise RuntimeError("must not be called")
