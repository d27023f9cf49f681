"""The codec: what it writes it reads back, in the schema's names and smallest dtypes."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.format import codec
from artprt.format.schema import BY_NAME, match
from artprt.runtime.skinning import SkinnedMesh
from artprt.samples.sample_character import SAMPLE_PATH


def test_a_character_reads_back_as_it_was_written():
    character = load_character(SAMPLE_PATH)
    tensors = codec.character_tensors(character.skeleton, character.mesh, character.clips.values())
    assert all(match(name) for name in tensors)
    mesh = SkinnedMesh(**codec.mesh_arrays(tensors))
    for name in ("positions", "normals", "triangles", "joints", "palette_nodes", "inverse_binds"):
        np.testing.assert_allclose(getattr(mesh, name), getattr(character.mesh, name), rtol=1e-6, atol=1e-7)
    assert np.abs(mesh.weights - character.mesh.weights).max() < 1 / 65535
    skeleton = codec.skeleton_arrays(tensors)
    np.testing.assert_array_equal(skeleton["parents"], character.skeleton.parents)
    np.testing.assert_allclose(skeleton["rest"]["rotation"], character.skeleton.rest.rotation, atol=1e-7)
    paths = codec.clip_arrays(tensors, 0)
    group = {g.path: g for g in next(iter(character.clips.values())).groups}
    assert set(paths) == set(group)
    for path, arrays in paths.items():
        np.testing.assert_array_equal(arrays["nodes"], group[path].nodes)
        np.testing.assert_allclose(arrays["times"], group[path].times, rtol=1e-6)


@pytest.mark.parametrize(("name", "count", "dtype"), [
    ("skin/joints", 256, np.uint8), ("skin/joints", 257, np.uint16),
    ("mesh/triangles", 65536, np.uint16), ("mesh/triangles", 65537, np.uint32),
    ("skeleton/parents", None, np.int32), ("mesh/positions", None, np.float32)])
def test_indices_take_the_smallest_dtype_the_schema_allows(name, count, dtype):
    assert codec.stored(name, np.zeros(3), count).dtype == dtype


def test_names_outside_the_schema_and_counts_beyond_its_dtypes_are_refused():
    with pytest.raises(KeyError, match="mesh/colours"):
        codec.stored("mesh/colours", np.zeros(3))
    with pytest.raises(ValueError, match="skin/joints"):
        codec.stored("skin/joints", np.zeros(3), 70000)


def test_int8_model_tensors_are_decoded_and_index_tensors_kept():
    arrays = {"coefficients": np.linspace(-1, 1, 2 * 3 * 4 * 2).reshape(2, 3, 4, 2),
              "rows": np.arange(5, dtype=np.uint16)}
    for name in ("feature_mean", "pose_basis", "projection", "basis"):
        arrays[name] = np.ones((2, 2, 2) if name in ("projection", "basis") else (2,) * (1 + (name == "pose_basis")))
    stored = codec.model_tensors("blocks", arrays, {"coefficients": "I8"})
    assert stored["blocks/coefficients"].dtype == np.int8 and BY_NAME["blocks/coefficients"].block_scales
    assert stored["blocks/coefficients.scale"].shape == (2, 2)
    group, decoded = codec.model_arrays(stored)
    assert group == "blocks" and decoded["rows"].dtype == np.uint16
    np.testing.assert_allclose(decoded["coefficients"], arrays["coefficients"],
                               atol=float(stored["blocks/coefficients.scale"].max()) / 2 + 1e-7)
