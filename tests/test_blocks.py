"""Vertex blocks: exact at full rank, and a truncation error that falls as blocks keep more."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.blocks import BlockModel, dominant_joint_blocks
from artprt.exporter.export import frame_features
from artprt.exporter.fit import FitSums, LinearTransferFit
from artprt.exporter.frames import parse_clip_list, select_frames
from artprt.exporter.metrics import transfer_error
from artprt.runtime.features import PoseFeatures
from artprt.samples.sample_character import SAMPLE_PATH


@pytest.fixture(scope="module")
def fitted():
    source = load_character(SAMPLE_PATH)
    frames = select_frames(source, parse_clip_list("walk,wave"), fps=10.0)
    features = frame_features(source, PoseFeatures(source.skeleton), frames)
    transfer = bake(source, frames, BakeSettings(rays=16), jobs=2, progress=False).transfer
    sums = FitSums(features, [f.clip for f in frames], transfer.shape[1], 4, components=6)
    for index, frame in enumerate(transfer):
        sums.add(index, frame)
    return source, features, LinearTransferFit(pose_components=6).fit(sums)


def test_blocks_cover_every_vertex_once(fitted):
    source, _, _ = fitted
    blocks = dominant_joint_blocks(source.mesh)
    assert np.array_equal(np.sort(np.concatenate(blocks)), np.arange(source.mesh.vertex_count))


def test_full_rank_blocks_are_the_fit_itself(fitted):
    source, features, fit = fitted
    model = BlockModel(fit, dominant_joint_blocks(source.mesh), 6, 16 * 7, encodings=("F32", "F32"))
    for f in features[::7]:
        np.testing.assert_allclose(model.evaluate(f), fit.model().evaluate(f), rtol=1e-4, atol=1e-5)


def test_smaller_blocks_cost_error_and_save_bytes(fitted):
    source, features, fit = fitted
    blocks = dominant_joint_blocks(source.mesh)
    full = fit.predict(features)
    models = [BlockModel(fit, blocks, a, k) for a, k in ((2, 2), (4, 6), (6, 16))]
    errors = [transfer_error(np.array([m.evaluate(f) for f in features]), full) for m in models]
    assert errors == sorted(errors, reverse=True) and errors[-1] < 0.05
    assert [m.bytes for m in models] == sorted(m.bytes for m in models)
