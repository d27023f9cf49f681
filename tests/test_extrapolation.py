"""Poses beyond the training poses: an asset's model clamps a pose's features, then its
principal coordinates, to the boxes of its training poses (FORMAT.md §3.4,
``feature_range`` and ``coordinate_range``), in the crowd path (fold) and the analysis
path (evaluate) alike; no training pose is clamped; a crossed or misshapen box is
refused by name."""

import re

import numpy as np
import pytest
from prt_assets import block_tensors, tiny_metadata

from artprt.exporter.fit import training_ranges
from artprt.format import FormatError, asset_bytes, validate_asset, write_asset
from artprt.format.codec import model_arrays, model_tensors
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


def clamped_coordinates(model, features):
    """a of the features clamped to their box, clamped to the coordinates' box."""
    return np.clip(coordinates_of(model, np.clip(features, *model.feature_range)), *model.coordinate_range)


def on_coordinates(model):
    """The same model taking its principal coordinates as its features, without a box:
    the reference of what a clamped model must give."""
    if isinstance(model, TransferModel):
        return TransferModel(model.coefficients, None, None, model.vertex_basis)
    a = model.pose_components
    return BlockTransferModel(model.coefficients, np.zeros(a, np.float32), np.eye(a, dtype=np.float32),
                              model.projection, model.basis, model.rows, model.frames)


def test_a_pose_beyond_the_boxes_is_answered_as_the_clamped_pose(character):
    model, light = character.model, Lighting.preset("sky", order=4)
    crowd = character.new_instances(2)
    character.sample(crowd, "crouch", [0.3, BOTTOM])
    character.evaluate(crowd, light)
    for box, (inside, beyond) in ((model.feature_range, crowd.features),
                                  (model.coordinate_range, coordinates_of(model, crowd.features))):
        assert np.all((inside >= box[0]) & (inside <= box[1]))
        assert np.any((beyond < box[0]) | (beyond > box[1])), "the crouch's bottom should leave the training boxes"
    reference = on_coordinates(model)
    clamped = clamped_coordinates(model, crowd.features)
    beyond = coordinates_of(model, crowd.features[1])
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


def in_batches(model, rows, batch):
    """The model's transfer of ``rows``, evaluated ``batch`` rows at a time."""
    return np.concatenate([model.evaluate_batch(rows[i:i + batch]) for i in range(0, len(rows), batch)])


@pytest.mark.parametrize("encoding", ["F32", "F16", "I8"])
def test_no_training_pose_is_clamped_whatever_the_encoding_and_batch(encoding):
    """The coordinates' box is made from the stored (decoded) mean and basis in the
    runtime's float32 arithmetic and widened by a hair, so the training poses give the
    unclamped model's answer to the bit in any batch, and the boxes hug them."""
    rng = np.random.default_rng(3)
    features = rng.normal(size=(2000, 90)) * rng.uniform(0.1, 2.0, size=90)
    mean = features.mean(axis=0)
    axes = np.linalg.svd(features - mean, full_matrices=False)[2][:24].T
    arrays = {"feature_mean": mean, "pose_basis": axes, "coefficients": rng.normal(size=(4, 9, 25)),
              "vertex_basis": rng.normal(size=(30, 4))}
    tensors = model_tensors("model", arrays, {"pose_basis": encoding, "feature_mean": encoding})
    boxes = model_tensors("model", training_ranges(model_arrays(tensors)[1], features), {})
    plain = model_from_tensors(tensors)
    boxed = model_from_tensors({**tensors, **boxes})
    for batch in (1, 7, 32, len(features)):
        rows = features[:max(batch, 64)]
        # float32 products round differently in another batch shape: compare like with like
        np.testing.assert_array_equal(in_batches(boxed, rows, batch), in_batches(plain, rows, batch),
                                      err_msg=f"batch {batch}")
    for name, rows in (("feature_range", features.astype(np.float32)),
                       ("coordinate_range", coordinates_of(plain, features))):
        low, high = boxes[f"model/{name}"]
        width = rows.max(axis=0) - rows.min(axis=0)
        assert np.all((low <= rows.min(axis=0)) & (high >= rows.max(axis=0)))
        assert np.all((rows.min(axis=0) - low <= 1e-4 * width) & (high - rows.max(axis=0) <= 1e-4 * width))
    beyond = features[:1] + 10 * (features.max(axis=0) - features.min(axis=0))
    assert np.abs(boxed.evaluate(beyond) - plain.evaluate(beyond)).max() > 0


def test_the_exported_boxes_hold_the_training_poses(sample_asset):
    """The asset's boxes are its training poses': poses of the clips it trained on are
    inside them (between training frames, to rounding: a joint the clips never turn has
    a box of width 0)."""
    character = Character.load(sample_asset[0])
    crowd = character.new_instances(3)
    character.sample(crowd, ["walk", "wave", "crouch"], [0.5, 0.9, 0.2])
    character.evaluate(crowd, Lighting.preset("sky", order=4))  # which computes the features
    model = character.model
    assert np.abs(crowd.features).max() > 0.1
    for (low, high), rows in ((model.feature_range, crowd.features),
                              (model.coordinate_range, coordinates_of(model, crowd.features))):
        assert np.all(low <= high) and np.all((rows >= low - 1e-6) & (rows <= high + 1e-6))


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
    f = tensors["blocks/feature_mean"].shape[0]
    path.write_bytes(asset_bytes({**tensors, "blocks/feature_range": np.array([[1.0] * f, [0.0] * f], np.float32)},
                                 {**tiny_metadata(), "schema_version": SCHEMA_VERSION}))
    assert validate_asset(path) == [f"{path}: blocks/feature_range: feature 0's low 1 is above its high 0"]
