"""Vertex blocks: exact at full rank, a truncation estimate that is the measured error,
and a runtime (CPU and GPU) that shades them as the transfer says."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.blocks import BlockReduction, BlockSpectra, block_model, block_quantization_error, block_rows
from artprt.exporter.export import sample_features
from artprt.exporter.fit import FitSums, LinearTransferFit, search_reduction
from artprt.exporter.frames import parse_clip_list, select_samples
from artprt.exporter.metrics import transfer_error, weighted_squares
from artprt.runtime import Character, Lighting
from artprt.runtime.features import PoseFeatures
from artprt.runtime.render import Renderer
from artprt.samples.sample_character import SAMPLE_PATH

SIZE = 512


@pytest.fixture(scope="module")
def fitted():
    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list("walk,wave"), fps=10.0)
    features = sample_features(source, PoseFeatures(source.skeleton), frames)
    transfer = bake(source, frames, BakeSettings(rays=16), jobs=2, progress=False).transfer
    sums = FitSums(features, [f.clip for f in frames], transfer.shape[1], 4, components=6)
    for index, frame in enumerate(transfer):
        sums.add(index, frame)
    fit = LinearTransferFit(pose_components=6).fit(sums)
    return source, features, sums, BlockSpectra(fit, block_rows(source.mesh, SIZE), SIZE)


def test_rows_give_every_vertex_its_own_slot_grouped_by_joint(fitted):
    source, _, _, spectra = fitted
    rows = block_rows(source.mesh, SIZE)
    assert np.array_equal(np.sort(rows), np.arange(source.mesh.vertex_count))
    mesh = source.mesh
    strongest = mesh.palette_nodes[mesh.joints[np.arange(mesh.vertex_count), np.argmax(mesh.weights, axis=1)]]
    assert np.all(np.diff(strongest[np.argsort(rows)]) >= 0)  # joint by joint
    assert spectra.block_count == -(-mesh.vertex_count // SIZE)


def test_full_rank_blocks_are_the_fit_itself(fitted):
    _, features, _, spectra = fitted
    model = block_model(spectra, 6, 16 * 7, {})
    runtime = model.runtime_model()
    assert model.truncation_error < 1e-6
    for f in features[::7]:
        np.testing.assert_allclose(runtime.evaluate(f), spectra.fit.model().evaluate(f), rtol=1e-4, atol=1e-5)


def test_truncation_estimate_is_the_error_against_the_fit_on_training_frames(fitted):
    """The search ranks by this estimate: it must be the measured error, not a bound."""
    _, features, sums, spectra = fitted
    fit, exact = spectra.fit, spectra.fit.predict(features)
    for r, k in ((2, 3), (4, 8), (6, 16)):
        model = block_model(spectra, r, k, {})
        squared = weighted_squares(model.runtime_model().evaluate_batch(features), exact)[0]
        measured = np.sqrt(squared / fit.training_energy_)
        assert model.truncation_error == pytest.approx(measured, rel=1e-3)
        assert spectra.tails([r, 6])[r][k] == pytest.approx(model.truncation_error ** 2 * fit.training_energy_,
                                                             rel=1e-6)


def test_quantization_estimate_is_the_error_storage_adds_on_training_frames(fitted):
    _, features, _, spectra = fitted
    encodings = {"basis": "I8", "coefficients": "I8", "projection": "I8"}
    exact, stored = block_model(spectra, 4, 8, {}), block_model(spectra, 4, 8, encodings)
    estimate = block_quantization_error(stored, spectra)
    squared = weighted_squares(stored.runtime_model().evaluate_batch(features),
                               exact.runtime_model().evaluate_batch(features))[0]
    measured = np.sqrt(squared / spectra.fit.training_energy_)
    assert 0 < estimate == pytest.approx(measured, rel=1e-2)


def test_smaller_blocks_cost_error_and_save_bytes(fitted):
    _, features, _, spectra = fitted
    full = spectra.fit.predict(features)
    models = [block_model(spectra, r, k, {"basis": "I8", "coefficients": "F16"})
              for r, k in ((2, 2), (4, 6), (6, 16))]
    errors = [transfer_error(m.runtime_model().evaluate_batch(features), full) for m in models]
    assert errors == sorted(errors, reverse=True) and errors[-1] < 0.05
    assert [m.bytes for m in models] == sorted(m.bytes for m in models)


def test_the_search_keeps_its_budget_and_measures_quantization(fitted):
    source, features, sums, spectra = fitted
    layout = BlockReduction({SIZE: (spectra.rows, None)}, pose_grid=(4, 6), block_pose_grid=(2, 4), block_vertex_grid=(4, 8))
    chosen = search_reduction(sums, budget_bytes=60_000, layout=layout)
    assert chosen.bytes <= 60_000 and chosen.blocks["block_size"] == SIZE
    assert chosen.bytes == sum(a.nbytes for a in chosen.stored().values())
    measured = transfer_error(chosen.runtime_model().evaluate_batch(features), chosen.fit.predict(features))
    assert chosen.estimated_error >= chosen.fit.cv_error_
    assert measured < chosen.estimated_error


def test_tail_bounds_are_lower_bounds_of_the_exact_tails(fitted):
    _, _, _, spectra = fitted
    grid = [1, 2, 4, 6]
    bounds, exact = spectra.tail_bounds(grid, 12), spectra.tails(grid, 12)
    for r in grid:
        assert np.all(bounds[r] <= exact[r] * (1 + 1e-9) + 1e-12)
    assert np.allclose(bounds[6], exact[6])  # at the largest R the bound is the tail
    assert np.any(bounds[1] < exact[1] * 0.999)  # and below it, a bound


class _Exhaustive(BlockReduction):
    """Every candidate made exact up front: the search as it was before its bounds."""

    def candidates(self, fits):
        return self.refine(fits, list(super().candidates(fits)))


@pytest.mark.parametrize("ask", [{"budget_bytes": 40_000}, {"budget_bytes": 90_000}, {"target_error": 0.2}])
def test_pruning_by_bounds_chooses_what_an_exhaustive_search_chooses(fitted, ask):
    _, _, sums, spectra = fitted
    grids = dict(pose_grid=(4, 6), block_pose_grid=(1, 2, 3, 4, 6), block_vertex_grid=(2, 4, 6, 8, 12))
    partitions = {SIZE: (spectra.rows, None), 256: (block_rows(fitted[0].mesh, 256), None)}
    pruned = search_reduction(sums, layout=BlockReduction(partitions, **grids), **ask)
    exhaustive = search_reduction(sums, layout=_Exhaustive(partitions, **grids), **ask)
    assert pruned.describe() == exhaustive.describe()


def test_block_runtime_paths_agree(fitted):
    """evaluate, evaluate_batch, and a crowd's folded weights (what the GPU reads) and radiance."""
    _, features, _, spectra = fitted
    model = block_model(spectra, 4, 8, {"basis": "I8"}).runtime_model()
    lights = np.random.default_rng(1).normal(size=(3, 16, 3)).astype(np.float32)
    batch = model.evaluate_batch(features[:3])
    work, weights = model.new_work(3), np.empty((model.block_count, 3, 3, model.vertex_components), np.float32)
    model.fold(features[:3], lights.transpose(0, 2, 1)[None], weights, work)
    radiance = model.radiance(weights, np.empty((len(model.rows), 3, 3), np.float32), work)
    basis, blocks = model.vertex_rows()
    for i, (f, transfer) in enumerate(zip(features[:3], batch)):
        np.testing.assert_allclose(model.evaluate(f), transfer, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(radiance[:, i], transfer @ lights[i], rtol=1e-3, atol=1e-4)
        per_vertex = weights[blocks, i]  # (V, 3, K)
        np.testing.assert_allclose(np.einsum("vk,vck->vc", basis, per_vertex), radiance[:, i], rtol=1e-3, atol=1e-4)


def test_a_block_model_refuses_rows_beyond_its_slots(fitted):
    _, _, _, spectra = fitted
    model = block_model(spectra, 2, 2, {}).runtime_model()
    rows = model.rows.copy()
    rows[0] = model.block_count * model.basis.shape[1]
    with pytest.raises(ValueError, match="block rows must be slots below"):
        type(model)(model.coefficients, model.feature_mean, model.pose_basis, model.projection, model.basis, rows)


def test_default_export_holds_joint_blocks_and_the_gpu_shades_them_as_the_cpu(sample_blocks_asset):
    character = Character.load(sample_blocks_asset)
    assert character.model.frames is not None and character.model.block_count > 1
    crowd = character.new_instances(2)
    character.sample(crowd, ["wave", "crouch"], [0.7, 1.2])
    character.evaluate(crowd, Lighting.preset("sky", order=4))
    renderer = Renderer(character, size=(64, 48), instances=2)
    try:
        renderer.show(crowd)
        radiance = renderer.capture()[2]
    finally:
        renderer.release()
    for i in range(2):
        np.testing.assert_allclose(crowd.radiance[i], character.transfer(crowd.poses[i]) @ crowd.character_lights[i]
                                   * character.albedo_over_pi, rtol=1e-3, atol=1e-5)
    # relative, but not below 1e-2: where the model cancels the capsule prior, float32
    # rounding of either (a few 1e-6 of their size) is all that is left
    relative = np.abs(radiance - crowd.radiance) / np.maximum(np.abs(crowd.radiance), 1e-2)
    assert relative.max() <= 1e-3


def test_character_frame_blocks_are_still_exported_on_request(sample_asset, tmp_path):
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.format import read_asset, validate_asset

    path = tmp_path / "blocks.prt"
    options = ExportOptions(train=parse_clip_list("walk,wave,crouch@0%:50%"), rays=32, budget_mb=0.3, augment=0,
                            layout="blocks")
    report = export(SAMPLE_PATH, path, options, jobs=2, cache=BakeCache(sample_asset[1]), progress=False)
    assert validate_asset(path) == [] and "blocks/coefficients" in read_asset(path)
    character = Character.load(path)
    assert character.model.frames is None and "joint_frames" not in character.metadata["fit"]["blocks"]
    assert report["training_error"] < 0.2 and report["model_bytes"] <= 3e5
