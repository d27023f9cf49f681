"""Flat triangles: a primitive without NORMAL gets the posed triangle's normal at its
corners in every pose, from ``SkinnedMesh.skin``, indexed or not, as the glTF spec asks:
an indexed one is given a vertex per corner (``gltf_import.per_corner``), so the same
triangles shade the same however they are indexed."""

from dataclasses import replace

import numpy as np
import pytest
from rigs import bend_rig, strip_triangles

from artprt.exporter import load_character
from artprt.format import SCHEMA_VERSION
from artprt.exporter.gltf_import import vertex_normals
from artprt.runtime import Character
from artprt.runtime.render import Renderer
from artprt.runtime.skinning import SkinnedMesh, SkinningWork
from helpers import shared_asset

# A strip of unindexed triangles along +Y across the joint at y = 1, corners weighted
# from joint 0 to joint 1, so the bend reshapes the triangles that span the joint.


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def degrees(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), axis=-1), -1.0, 1.0)))


def face_normals(positions, triangles):
    """Posed face normals in float64 from the skinned corners."""
    p = np.asarray(positions, dtype=np.float64)[triangles]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def skinned_rest_normals(character, pose):
    """What the mesh's normals would be without flat triangles: rest normals skinned."""
    plain = replace(character.mesh, flat_triangles=None)
    palette = plain.palette_matrices(character.rig.global_matrices(pose))[None]
    positions, normals = np.empty((2, 1, plain.vertex_count, 3), np.float32)
    plain.skin(palette, positions, normals)
    return normals[0]


def test_synthetic_unindexed_primitive_gets_posed_face_normals(tmp_path):
    character = load_character(bend_rig(tmp_path))
    mesh = character.mesh
    assert np.array_equal(mesh.flat_triangles, np.arange(2 + len(strip_triangles()) // 3))  # the quad's 2 too
    np.testing.assert_array_equal(mesh.positions[6:], strip_triangles())  # unindexed: its vertices as they are
    pose = character.clip("bend").sample(1.0)
    positions, normals = character.rig.skin(pose)
    flat = mesh.triangles[mesh.flat_triangles[2:]]
    face = face_normals(positions, flat)
    assert np.max(degrees(normals[flat], face[:, None])) < 1e-3
    assert np.allclose(np.linalg.norm(normals[flat], axis=-1), 1, atol=1e-6)
    # the bend reshapes the triangles that span the joint: skinned rest normals differ there
    assert np.max(degrees(skinned_rest_normals(character, pose)[flat], face[:, None])) > 5


def test_synthetic_indexed_primitive_gets_per_corner_flat_normals(tmp_path):
    """The quad, indexed with shared corners, becomes a vertex per corner in triangle
    order, each with its posed triangle's normal, as the unindexed strip does."""
    character = load_character(bend_rig(tmp_path))
    mesh = character.mesh
    assert mesh.vertex_count == 6 + len(strip_triangles())
    assert np.array_equal(mesh.flat_triangles, np.arange(len(mesh.triangles)))
    quad = np.array([[0, 0.5, 0.5], [0, 1.5, 0.5], [0.3, 1.5, 0.5], [0.3, 0.5, 0.5]], np.float32)
    np.testing.assert_array_equal(mesh.positions[:6], quad[[0, 3, 2, 0, 2, 1]])
    pose = character.clip("bend").sample(0.6)
    positions, normals = character.rig.skin(pose)
    face = face_normals(positions, mesh.triangles[:2])
    assert np.max(degrees(normals[:6].reshape(2, 3, 3), face[:, None])) < 1e-3


def test_indexed_normal_less_character_is_all_flat(tmp_path):
    from gltf_files import without_normals
    from artprt.samples.sample_character import SAMPLE_PATH

    stripped = load_character(without_normals(SAMPLE_PATH, tmp_path))
    assert stripped.mesh.vertex_count == 3 * len(stripped.mesh.triangles)
    assert np.array_equal(stripped.mesh.flat_triangles, np.arange(len(stripped.mesh.triangles)))
    assert len(load_character(SAMPLE_PATH).mesh.flat_triangles) == 0  # has NORMAL


def test_fox_gets_posed_face_normals_for_a_crowd():
    character = load_character(shared_asset("Fox.glb"))
    mesh = character.mesh
    assert np.array_equal(mesh.flat_triangles, np.arange(len(mesh.triangles)))  # unindexed, no NORMAL
    poses = [clip.sample(t) for clip in character.clips.values() for t in (0.2 * clip.duration, 0.7 * clip.duration)]
    palette = np.array([mesh.palette_matrices(character.rig.global_matrices(p)) for p in poses])
    positions, normals = np.empty((2, len(poses), mesh.vertex_count, 3), np.float32)
    work = SkinningWork(mesh, len(poses))
    for _ in range(2):  # the scratch is reused from frame to frame
        mesh.skin(palette, positions, normals, work)
    for k, pose in enumerate(poses):
        face = face_normals(positions[k], mesh.triangles)
        corners = normals[k][mesh.triangles]
        assert np.max(degrees(corners, face[:, None])) < 0.05  # float32 corners of slivers
        one_positions, one_normals = character.rig.skin(pose)
        np.testing.assert_array_equal(one_normals, normals[k])  # a crowd skins as one instance does


def single_joint_mesh(positions, flat=True):
    """A SkinnedMesh of unindexed triangles bound to joint 0 (corner 2 of the first to joint 1)."""
    count = len(positions)
    joints = np.zeros((count, 1), np.int32)
    joints[2] = 1
    return SkinnedMesh(positions, vertex_normals(positions.astype(np.float64), np.arange(count).reshape(-1, 3)),
                       np.arange(count).reshape(-1, 3), joints, np.ones((count, 1)), np.arange(2),
                       np.broadcast_to(np.eye(4), (2, 4, 4)),
                       flat_triangles=np.arange(count // 3) if flat else None)


def test_a_posed_triangle_without_area_keeps_its_skinned_normals():
    corners = np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [2, 1, 0]])
    mesh = single_joint_mesh(corners)
    palette = np.broadcast_to(np.eye(4), (1, 2, 4, 4)).copy()
    palette[0, 0, :3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # joint 0 turned 90° about x
    palette[0, 1, :3, :3] = palette[0, 0, :3, :3]
    palette[0, 1, :3, 3] = (0.5, 0.0, -1.0)  # corner 2, turned to (0, 0, 1), onto the line of corners 0 and 1
    positions, normals = np.empty((2, 1, 6, 3), np.float32)
    mesh.skin(palette, positions, normals)
    assert np.all(face_normals(positions[0], mesh.triangles)[0] == 0)  # no area
    np.testing.assert_allclose(normals[0, :3], [[0, -1, 0]] * 3, atol=1e-6)  # +Z turned: skinned
    np.testing.assert_allclose(normals[0, 3:], [[0, -1, 0]] * 3, atol=1e-6)  # the posed face


def test_a_mirrored_joint_keeps_flat_normals_outward():
    corners = np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [2, 1, 0]])
    mesh = single_joint_mesh(corners)
    palette = np.broadcast_to(np.diag([-1.0, 1.0, 1.0, 1.0]), (1, 2, 4, 4)).copy()  # x mirrored
    positions, normals = np.empty((2, 1, 6, 3), np.float32)
    mesh.skin(palette, positions, normals)
    assert np.all(face_normals(positions[0], mesh.triangles)[:, 2] < 0)  # the winding turned
    np.testing.assert_allclose(normals[0], [[0, 0, 1]] * 6, atol=1e-6)  # as skinned normals stay
    plain = single_joint_mesh(corners, flat=False)
    plain.skin(palette, positions, normals)
    np.testing.assert_allclose(normals[0], [[0, 0, 1]] * 6, atol=1e-6)


# -- the .prt asset ----------------------------------------------------------------------


def fox_tensors():
    from artprt.exporter.asset_content import character_metadata, character_tensors

    fox = load_character(shared_asset("Fox.glb"))
    return fox, character_tensors(fox, clips=False), character_metadata(fox, clips=False)


def test_flat_triangles_round_trip_through_a_prt(tmp_path):
    from artprt.exporter.asset_content import write_character_asset
    from artprt.format import read_asset, validate_asset
    from artprt.runtime import Character
    from artprt.samples.sample_character import SAMPLE_PATH

    fox = load_character(shared_asset("Fox.glb"))
    write_character_asset(fox, tmp_path / "fox.prt", clips=False)
    assert validate_asset(tmp_path / "fox.prt") == []
    stored = read_asset(tmp_path / "fox.prt")["mesh/flat_triangles"]
    assert stored.dtype == np.uint16  # indices of 576 triangles
    np.testing.assert_array_equal(stored, fox.mesh.flat_triangles)
    runtime = Character.load(tmp_path / "fox.prt")
    np.testing.assert_array_equal(runtime.mesh.flat_triangles, fox.mesh.flat_triangles)
    pose = fox.clip("Run").sample(0.4)
    crowd = runtime.new_instances(1)
    crowd.poses[0].assign(pose)
    runtime.joint_matrices(crowd)
    runtime.skin(crowd)
    _, normals = fox.rig.skin(pose)  # the bake's, from float64 inverse binds and float32 weights
    face = face_normals(crowd.positions[0], fox.mesh.triangles)
    assert np.max(degrees(crowd.normals[0][fox.mesh.triangles], face[:, None])) < 0.05
    assert np.max(degrees(crowd.normals[0], normals)) < 0.05
    write_character_asset(load_character(SAMPLE_PATH), tmp_path / "sample.prt", clips=False)
    assert "mesh/flat_triangles" not in read_asset(tmp_path / "sample.prt")  # indexed, with NORMAL
    assert len(Character.load(tmp_path / "sample.prt").mesh.flat_triangles) == 0


def test_flat_triangle_indices_are_checked_on_every_read(tmp_path):
    from artprt.format import FormatError, asset_bytes, read_asset

    _, tensors, doc = fox_tensors()
    tensors["mesh/flat_triangles"] = tensors["mesh/flat_triangles"].copy()
    tensors["mesh/flat_triangles"][-1] = 576
    path = tmp_path / "bad.prt"
    path.write_bytes(asset_bytes(tensors, {**doc, "generator": "test", "schema_version": SCHEMA_VERSION}))
    with pytest.raises(FormatError, match="mesh/flat_triangles: index 576 is out of range for 576 triangles"):
        read_asset(path)


def test_validate_refuses_a_flat_triangle_that_shares_a_corner(tmp_path):
    from artprt.format import FormatError, asset_bytes, read_asset, validate_asset

    _, tensors, doc = fox_tensors()
    triangles = tensors["mesh/triangles"].copy()
    triangles[7, 1] = triangles[3, 2]  # triangle 7 now shares a corner with triangle 3
    tensors["mesh/triangles"] = triangles
    path = tmp_path / "shared.prt"
    path.write_bytes(asset_bytes(tensors, {**doc, "generator": "test", "schema_version": SCHEMA_VERSION}))
    read_asset(path)  # a count over every corner: not the plain read
    problems = validate_asset(path)
    assert problems == [f"{path}: mesh/flat_triangles: triangle 3 shares a corner with another triangle, "
                        "or repeats one"]
    with pytest.raises(FormatError, match="triangle 3 shares a corner"):
        read_asset(path, verify=True)


# -- the bake -----------------------------------------------------------------------------


def test_fox_bake_agrees_with_a_bake_with_posed_triangle_normals():
    """The bake with Fox's new normals against a reference traced with the posed
    triangles' normals (benchmarks/missing_normals.py's ``posed`` choice), at a finer
    ray count and another seed: the difference is the bake's noise, where skinned rest
    normals differ by their bias (E ≈ 0.14 there)."""
    from artprt.exporter.bake import BakeSettings, bake, posed_samples, trace_sample
    from artprt.exporter.frames import PoseSample
    from artprt.exporter.metrics import transfer_error

    character = load_character(shared_asset("Fox.glb"))
    triangles = character.mesh.triangles
    frames = [PoseSample("Walk", 0.3), PoseSample("Run", 0.5)]
    baked = bake(character, frames, BakeSettings(rays=256), jobs=2, progress=False).transfer
    reference, skinned_rest = [], []
    reference_settings = BakeSettings(rays=1024, seed=1000)
    plain = replace(character, rig=type(character.rig)(character.skeleton, replace(character.mesh, flat_triangles=None)))
    for k, ((positions, _), (_, rest_normals)) in enumerate(zip(posed_samples(character, frames),
                                                                posed_samples(plain, frames))):
        posed = unit(vertex_normals(positions.astype(np.float64), triangles)).astype(np.float32)
        reference.append(trace_sample(positions, posed, triangles, reference_settings, k))
        skinned_rest.append(trace_sample(positions, rest_normals, triangles, BakeSettings(rays=256), k))
    reference = np.array(reference)
    assert transfer_error(baked, reference) < 0.02  # 256-ray noise ≈ 0.0095, 1024-ray 0.0032
    assert transfer_error(np.array(skinned_rest), reference) > 0.05


def test_the_gpu_gives_flat_corners_the_normals_the_cpu_does():
    """Fox on the GPU path, a mirrored instance among them: transform feedback reads back
    the posed faces' normals the CPU's skinning writes."""
    source = load_character(shared_asset("Fox.glb"))
    character = Character(source.skeleton, source.mesh, dict(source.clips), None, None,
                          {"source": {"file": "Fox.glb"}})
    crowd = character.new_instances(3)
    crowd.placements[2, :3, :3] = np.diag([-1.0, 1.0, 1.0])  # mirrored: the faces' winding turns over
    character.sample(crowd, list(character.clips), [0.4, 0.3, 0.6])
    character.joint_matrices(crowd)
    character.skin(crowd)
    renderer = Renderer(character, size=(32, 32), instances=3)
    try:
        renderer.set_palette(crowd.palette)
        renderer.set_unshadowed(np.zeros((3, 16, 3)))
        positions, normals, _ = renderer.capture()
    finally:
        renderer.release()
    np.testing.assert_allclose(positions, crowd.positions, atol=1e-4)
    assert np.max(degrees(normals, crowd.normals)) < 0.1
    rest = skinned_rest_normals(source, crowd.poses[0])
    assert np.max(degrees(normals[0], rest)) > 30  # which the skinned rest normals are not


# -- the same triangles, indexed ------------------------------------------------------------


def welded(source, target, seed=5):
    """``source`` with each triangle primitive indexed: vertices with equal attributes
    merged (as ``gltf-transform weld`` merges them), in a shuffled order, the triangles
    kept in order: the same triangles, other vertices."""
    from gltf_variants import Variant

    variant = Variant(source)
    rng = np.random.default_rng(seed)
    for primitive in list(variant.triangle_primitives()):
        attributes = primitive["attributes"]
        values = {k: np.asarray(variant.values(a)) for k, a in attributes.items()}
        rows = np.hstack([v.reshape(len(v), -1).astype(np.float64) for v in values.values()])
        unique, corner_vertex = np.unique(rows, axis=0, return_inverse=True)
        shuffle = rng.permutation(len(unique))  # vertex k of the welded primitive is unique row shuffle[k]
        position = np.argsort(shuffle)
        for key, accessor in attributes.items():
            first = np.zeros(len(unique), np.int64)
            first[corner_vertex.ravel()[::-1]] = np.arange(len(rows))[::-1]  # a corner of each unique row
            data = np.ascontiguousarray(np.asarray(variant.doc.accessor(accessor, key))[first[shuffle]])
            old = variant.gltf["accessors"][accessor]
            view = variant.add_view(data.tobytes())
            attributes[key] = variant.add_accessor(**{k: v for k, v in old.items() if k not in ("bufferView", "byteOffset", "count")},
                                                   bufferView=view, count=len(unique))
        indices = position[corner_vertex.ravel()].astype(np.uint32)
        view = variant.add_view(indices.tobytes())
        primitive["indices"] = variant.add_accessor(bufferView=view, componentType=5125, count=len(indices), type="SCALAR")
    return variant.write(target)


def test_fox_welded_gives_the_same_posed_normals_and_bake(tmp_path):
    from artprt.exporter.bake import BakeSettings, bake
    from artprt.exporter.frames import ClipSpan, select_samples
    from artprt.exporter.metrics import transfer_error

    fox_path = shared_asset("Fox.glb")
    fox, weld = load_character(fox_path), load_character(welded(fox_path, tmp_path / "welded.glb"))
    indexed = position_count(tmp_path / "welded.glb")
    assert indexed < fox.mesh.vertex_count / 2  # the welded file shares its vertices
    np.testing.assert_array_equal(weld.mesh.positions, fox.mesh.positions)  # a vertex per corner, in corner order
    normals = []
    for character in (fox, weld):
        pose = character.clip("Walk").sample(0.4)
        normals.append(character.rig.skin(pose)[1])
    assert np.median(degrees(*normals)) <= 1.0 and np.max(degrees(*normals)) < 0.05  # float32 slivers
    frames = select_samples(fox, [ClipSpan("Walk", 0.0, 0.2)], 10.0)
    bakes = [bake(c, frames, BakeSettings(rays=64, seed=s), progress=False).transfer
             for c, s in ((fox, 0), (weld, 0), (fox, 1))]
    seed_noise = transfer_error(bakes[2], bakes[0])
    assert transfer_error(bakes[1], bakes[0]) <= 0.1 * seed_noise


def position_count(path):
    """Vertices of the first primitive's POSITION in ``path``."""
    from artprt.exporter.gltf_document import Document

    doc = Document.load(path)
    return doc.accessor_info(doc.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"], "")[2]
