"""Poses beyond the training poses: an asset's model clamps a pose's principal
coordinates to the box of its training poses (FORMAT.md §3.4, ``coordinate_range``), in
the crowd path (fold) and the analysis path (evaluate) alike; no training pose is
clamped; a crossed or misshapen box is refused by name."""

import re

import numpy as np
import pytest
from prt_assets import block_tensors, tiny_metadata

from artprt.exporter.fit import coordinate_range
from artprt.format import FormatError, asset_bytes, validate_asset, write_asset
from artprt.format.codec import model_tensors
from artprt.format.metadata import SCHEMA_VERSION
from artprt.runtime import Character
from artprt.runtime.lighting import Lighting
from artprt.runtime.transfer_model import BlockTransferModel, TransferModel, model_from_tensors

BOTTOM = 1.0  # the sample crouch's bottom: the assets train on its first half, which stops short of it


@pytest.fixture(scope="module", params=["global basis", "joint blocks"])
def character(request, sample_asset, sample_blocks_asset):
    return Character.load(sample_asset[0] if request.param == "global basis" else sample_blocks_asset)


def coordinates_of(model, features):
    """The unclamped principal coordinates a = pose_basisᵀ (f − feature_mean)."""
    return (np.asarray(features, np.float32) - model.feature_mean) @ model.pose_basis


def on_coordinates(model):
    """The same model taking its principal coordinates as its features, without a box:
    the reference of what a clamped model must give."""
    if isinstance(model, TransferModel):
        return TransferModel(model.coefficients, None, None, model.vertex_basis)
    a = model.pose_components
    return BlockTransferModel(model.coefficients, np.zeros(a, np.float32), np.eye(a, dtype=np.float32),
                              model.projection, model.basis, model.rows, model.frames)


def test_a_pose_beyond_the_box_is_answered_as_the_boxs_nearest_pose(character):
    model, light = character.model, Lighting.preset("sky", order=4)
    crowd = character.new_instances(2)
    character.sample(crowd, "crouch", [0.3, BOTTOM])
    character.evaluate(crowd, light)
    low, high = model.coordinate_range
    inside, beyond = coordinates_of(model, crowd.features)
    assert np.all((inside >= low) & (inside <= high))
    outside = (beyond < low) | (beyond > high)
    assert outside.any(), "the crouch's bottom should leave the training box"
    reference = on_coordinates(model)
    clamped = np.clip(np.stack([inside, beyond]), low, high)
    # the analysis path: the transfer is the unclamped model's at the clamped coordinates
    expected = reference.evaluate_batch(clamped)
    np.testing.assert_allclose(model.evaluate_batch(crowd.features), expected, rtol=1e-4,
                               atol=1e-4 * np.abs(expected).max())
    unclamped = reference.evaluate(beyond)
    assert np.abs(unclamped - expected[1]).max() > 1e-3 * np.abs(expected[1]).max()  # the clamp changed it
    # the crowd path: the weights a GPU gets are folded from the clamped coordinates too
    work, weights = reference.new_work(2), np.empty_like(crowd.weights)
    reference.fold(clamped, crowd.block_lights, weights, work)
    np.testing.assert_allclose(crowd.weights, weights, rtol=1e-4, atol=1e-4 * np.abs(weights).max())


@pytest.mark.parametrize("encoding", ["F32", "F16", "I8"])
def test_no_training_pose_is_clamped_whatever_the_pose_basis_encoding(encoding):
    """The box is made from the stored (decoded) mean and basis in the runtime's float32
    arithmetic, so the training poses give the model's answer to the bit, and reach
    every side of it."""
    rng = np.random.default_rng(3)
    features = rng.normal(size=(200, 12)) * rng.uniform(0.1, 2.0, size=12)
    mean = features.mean(axis=0)
    axes = np.linalg.svd(features - mean, full_matrices=False)[2][:5].T
    arrays = {"model/feature_mean": mean, "model/pose_basis": axes,
              "model/coefficients": rng.normal(size=(4, 9, 6)), "model/vertex_basis": rng.normal(size=(30, 4))}
    tensors = model_tensors(arrays, {"model/pose_basis": encoding, "model/feature_mean": encoding})
    box = coordinate_range(tensors, "model", features)
    plain = model_from_tensors(tensors)
    boxed = model_from_tensors({**tensors, "model/coordinate_range": box})
    np.testing.assert_array_equal(boxed.evaluate_batch(features), plain.evaluate_batch(features))
    coordinates = coordinates_of(plain, features)
    np.testing.assert_array_equal(box, np.stack([coordinates.min(axis=0), coordinates.max(axis=0)]))
    beyond = features[:1] + 10 * (features.max(axis=0) - features.min(axis=0))
    assert np.abs(boxed.evaluate(beyond) - plain.evaluate(beyond)).max() > 0


def test_the_exported_box_holds_the_training_poses(sample_asset):
    """The asset's box is its training poses': clip poses it trained on are inside it."""
    character = Character.load(sample_asset[0])
    crowd = character.new_instances(3)
    character.sample(crowd, ["walk", "wave", "crouch"], [0.5, 0.9, 0.2])
    coordinates = coordinates_of(character.model, crowd.features)
    low, high = character.model.coordinate_range
    assert np.all(low <= high) and np.all((coordinates >= low) & (coordinates <= high))


def test_a_crossed_or_misshapen_box_is_refused_by_name(tmp_path):
    tensors = block_tensors()
    a = tensors["blocks/pose_basis"].shape[1]
    wrong = {**tensors, "blocks/coordinate_range": np.zeros((2, a + 1), np.float32)}
    with pytest.raises(FormatError, match=re.escape(f"blocks/coordinate_range: shape [2, {a + 1}] does not match "
                                                    f"(2, A): A = {a} from blocks/pose_basis")):
        write_asset(tmp_path / "wrong.prt", wrong, tiny_metadata())
    crossed = np.array([[0.0] * a, [1.0] * a], np.float32)
    crossed[:, 1] = (0.5, -0.5)
    path = tmp_path / "crossed.prt"
    path.write_bytes(asset_bytes({**tensors, "blocks/coordinate_range": crossed},
                                 {**tiny_metadata(), "schema_version": SCHEMA_VERSION}))
    assert validate_asset(path) == [f"{path}: blocks/coordinate_range: coordinate 1's low 0.5 is above its high -0.5"]
