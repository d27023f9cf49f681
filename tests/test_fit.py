"""The fit on data whose answer is known: recovery, λ, streaming, ranks, quantization, budgets."""

import numpy as np
import pytest

from artprt.exporter.fit import (FOLD_SCHEMES, FitSums, GlobalReduction, LinearTransferFit, full_model,
                                 held_out_sets, reduce_vertices, search_reduction, sketched_error)
from artprt.exporter.frames import DYNAMIC, PoseSample, fold_group

V, ORDER = 40, 2
C = ORDER * ORDER


def linear_data(frames=240, features=8, noise=0.01, seed=0, rank=None, clips=6):
    """Features, transfer (frames, V, C) = intercept + f·W + noise, and clip labels."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(frames, features))
    if rank is not None:
        x = x[:, :rank] @ rng.normal(size=(rank, features))
    w = rng.normal(size=(features, V * C))
    b = 2.0 + rng.normal(size=V * C)
    y = x @ w + b + noise * rng.normal(size=(frames, V * C))
    groups = [f"clip{i * clips // frames}" for i in range(frames)]
    return x, y.reshape(frames, V, C), groups, (w, b)


def sums_of(x, y, groups, order=None, components=None):
    sums = FitSums(x, groups, V, ORDER, components=components)
    for i in (range(len(x)) if order is None else order):
        sums.add(i, y[i])
    return sums


def test_the_fit_recovers_a_known_linear_model():
    x, y, groups, (w, b) = linear_data()
    fit = LinearTransferFit().fit(sums_of(x, y, groups))
    np.testing.assert_allclose(fit.feature_slopes(), w, atol=0.01)
    predicted = fit.predict(x[:10])
    np.testing.assert_allclose(predicted, (x[:10] @ w + b).reshape(10, V, C), atol=0.02)
    assert fit.cv_error_ < 0.02 and fit.cv_["mean_transfer_error"] > 0.3


def test_cross_validation_regularizes_more_when_the_data_say_less():
    x, y, groups, _ = linear_data(frames=60, features=30, noise=0.01)
    clean = LinearTransferFit().fit(sums_of(x, y, groups))
    x, y, groups, _ = linear_data(frames=60, features=30, noise=8.0)
    noisy = LinearTransferFit().fit(sums_of(x, y, groups))
    assert clean.ridge_ <= 1e-4 < noisy.ridge_
    errors = noisy.cv_["errors"]
    assert errors[np.argmin(errors)] < errors[0]  # a real minimum, not the smallest λ


def test_streaming_in_any_order_and_merging_equal_the_batch_solution():
    x, y, groups, _ = linear_data(frames=100)
    shuffled = sums_of(x, y, groups, order=np.random.default_rng(1).permutation(100))
    first, second = FitSums(x, groups, V, ORDER), FitSums(x, groups, V, ORDER)
    for i in range(100):
        (first if i % 3 else second).add(i, y[i])  # two machines, each with some frames
    merged = first.merge(second)
    ridge = 0.05
    fits = [LinearTransferFit(ridge=ridge).fit(s) for s in (shuffled, merged)]
    # batch ridge in closed form, λ in units of the mean feature variance
    xc = x - x.mean(axis=0)
    scale = np.trace(xc.T @ xc) / x.shape[1]
    yc = y.reshape(100, -1) - y.reshape(100, -1).mean(axis=0)
    batch = np.linalg.solve(xc.T @ xc + ridge * scale * np.eye(x.shape[1]), xc.T @ yc)
    for fit in fits:
        np.testing.assert_allclose(fit.feature_slopes(), batch, atol=2e-4)
    in_place = LinearTransferFit(ridge=ridge).fit(shuffled, consume=True)
    np.testing.assert_allclose(in_place.feature_slopes(), batch, atol=2e-4)
    assert in_place.coefficients_ is shuffled.moments
    with pytest.raises(ValueError, match="consumed"):
        LinearTransferFit(ridge=ridge).fit(shuffled)
    np.testing.assert_allclose(fits[0].cv_["errors"], fits[1].cv_["errors"], rtol=1e-9)
    with pytest.raises(ValueError, match="different frames"):
        sums_of(x, y, groups).merge(sums_of(x, y, groups))
    with pytest.raises(ValueError, match="never added"):
        LinearTransferFit().fit(FitSums(x, groups, V, ORDER))
    with pytest.raises(ValueError, match="every feature axis"):
        LinearTransferFit().fit(sums_of(x, y, groups, components=4))


def test_pca_at_the_data_rank_is_exact():
    x, y, groups, _ = linear_data(frames=120, features=10, noise=0.0, rank=3)
    sums = sums_of(x, y, groups)
    fit = LinearTransferFit(ridge=0.0, pose_components=3).fit(sums)
    reduced = reduce_vertices(fit, vertex_components=C * 4)  # rank of the model: C·(A + 1)
    exact = y.reshape(120, V, C)
    model = reduced.runtime_model()
    np.testing.assert_allclose(model.evaluate_batch(x), exact, atol=2e-3)
    assert reduced.truncation_error < 1e-6
    smaller = reduce_vertices(fit, vertex_components=3)
    assert smaller.truncation_error > 0.01  # dropping components costs what the spectrum says
    estimate = smaller.runtime_model().evaluate_batch(x)
    actual = np.sqrt(np.sum(smaller_weights() * (estimate - exact) ** 2) / np.sum(smaller_weights() * exact**2))
    assert actual == pytest.approx(smaller.truncation_error, rel=1e-3)


def smaller_weights():
    return np.repeat(1.0 / (np.arange(ORDER) + 1.0) ** 2, 2 * np.arange(ORDER) + 1)


def test_quantized_models_stay_within_their_documented_error():
    x, y, groups, _ = linear_data(frames=120, features=10)
    fit = LinearTransferFit(pose_components=6).fit(sums_of(x, y, groups))
    exact = reduce_vertices(fit, 12).runtime_model()
    half = reduce_vertices(fit, 12, {"vertex_basis": "F16", "coefficients": "F16"}).runtime_model()
    eight = reduce_vertices(fit, 12, {"vertex_basis": "I8"})
    stored = eight.stored()
    for f in x[:5]:
        t, z = exact.evaluate(f), exact.coefficients @ exact.pose_coordinates(f).copy()
        # float16: each factor within 2⁻¹¹ relative, so the product within about 2⁻¹⁰ of |U||Z|
        bound16 = 2.0**-10 * (np.abs(exact.vertex_basis) @ np.abs(z)) + 1e-6
        assert np.all(np.abs(half.evaluate(f) - t) <= bound16)
        # int8 vertex basis: each entry within scale/2 of its column
        bound8 = (stored["model/vertex_basis.scale"] / 2) @ np.abs(z) + 1e-5
        assert np.all(np.abs(eight.runtime_model().evaluate(f) - t) <= bound8)


def test_the_search_keeps_to_the_budget_or_the_target():
    x, y, groups, _ = linear_data(frames=120, features=10)
    sums = sums_of(x, y, groups)
    full = full_model(LinearTransferFit().fit(sums))
    budget = full.bytes // 3
    chosen = search_reduction(sums, budget_bytes=budget, layout=GlobalReduction((2, 4, 8), (4, 8, 16, 32)))
    assert chosen.bytes <= budget and chosen.estimated_error < 0.5
    assert chosen.bytes == sum(a.nbytes for a in chosen.stored().values())
    target = search_reduction(sums, target_error=0.05, layout=GlobalReduction((2, 4, 10), (8, 16, 32, 44)))
    assert target.estimated_error <= 0.05 and target.pose_components == 10
    with pytest.raises(ValueError, match="no reduction fits"):
        search_reduction(sums, budget_bytes=10, layout=GlobalReduction((2,), (4,)))


def test_held_out_sets_are_time_blocks_of_every_clip_or_whole_clips():
    groups = ["a"] * 8 + ["b"] * 4 + ["c"] * 12
    blocks = held_out_sets(groups, "blocks", blocks=4)
    assert len(blocks) == 4 and np.all(np.sum(blocks, axis=0) == 1)
    assert [np.flatnonzero(b)[:2].tolist() for b in blocks][0] == [0, 1]
    assert all(b[[0, 8, 12]].tolist() == [True] * 3 for b in blocks[:1])
    clips = held_out_sets(groups, "clips")
    assert [int(c.sum()) for c in clips] == [8, 4, 12]
    assert len(held_out_sets(["a"] * 10, "clips")) == 4  # one clip: contiguous blocks


@pytest.mark.parametrize("scheme", FOLD_SCHEMES)
def test_the_augmenters_poses_train_in_every_fold_and_are_held_out_in_none(scheme):
    """Even beside a clip that happens to be called what the augmenter calls its poses."""
    clip, pose = PoseSample(DYNAMIC, 0.5), PoseSample(DYNAMIC, 3.0, pose=object())
    groups = ["a"] * 8 + [fold_group(pose)] * 10 + [fold_group(clip)] * 4 + ["c"] * 12
    folds = held_out_sets(groups, scheme)
    counts = np.sum(folds, axis=0)
    augmented = np.array([g is None for g in groups])
    assert np.all(counts[augmented] == 0) and np.all(counts[~augmented] == 1)
    assert len(folds) == (3 if scheme == "clips" else 4)
    only = held_out_sets([None] * 12, scheme)  # no clip frame at all: the poses are held out after all
    assert len(only) == 4 and np.all(np.sum(only, axis=0) == 1)


def test_rank_deficient_features_are_clamped_not_divided_by_zero():
    x, y, groups, _ = linear_data(frames=80, features=6)
    x = np.concatenate([x, np.zeros((80, 5)), x[:, :2]], axis=1)  # idle and repeated features
    sums = sums_of(x, y, groups)
    assert sums.components == 6 and sums.complete
    for fit in (LinearTransferFit(ridge=0.0).fit(sums), LinearTransferFit(pose_components=50).fit(sums)):
        assert np.all(np.isfinite(fit.coefficients_)) and fit.components_ == 6
    reduced = reduce_vertices(LinearTransferFit(pose_components=50).fit(sums), 10_000)
    assert reduced.pose_components == 6 and np.all(np.isfinite(reduced.arrays["coefficients"]))


def test_a_target_is_met_even_when_the_smallest_candidates_lose_it_to_quantization():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(120, 10))
    slopes = rng.normal(size=(10, 2)) @ rng.normal(size=(2, V * C))  # a model of low vertex rank
    y = (x @ slopes + 1.0).reshape(120, V, C)
    sums = sums_of(x, y, [f"clip{i // 20}" for i in range(120)])
    exact = reduce_vertices(LinearTransferFit(pose_components=10).fit(sums), C * 11).estimated_error
    target = exact * (1 + 1e-6)  # only float32 storage keeps it
    grid = (12, 16, 20, 24, 28, 32, 36, 40, 44)
    chosen = search_reduction(sums, target_error=target, layout=GlobalReduction((10,), grid))
    assert chosen.estimated_error <= target


def test_sketched_cross_validation_matches_brute_force_held_out_fits():
    x, y, groups, _ = linear_data(frames=160, features=8, noise=0.5)
    y[..., 1:] += 3.0 * np.random.default_rng(9).normal(size=y[..., 1:].shape)  # band 1 noisier: weights matter
    ridge = 0.1
    fit = LinearTransferFit(ridge=ridge).fit(sums_of(x, y, groups))
    w = np.tile(smaller_weights(), V)
    flat = y.reshape(len(y), -1)
    squared = energy = 0.0
    for held in held_out_sets(groups):
        train = ~held
        mu, mean = x[train].mean(axis=0), flat[train].mean(axis=0)
        xc = x[train] - mu
        scale = np.trace(xc.T @ xc) / x.shape[1]
        slopes = np.linalg.solve(xc.T @ xc + ridge * scale * np.eye(x.shape[1]), xc.T @ (flat[train] - mean))
        residual = flat[held] - mean - (x[held] - mu) @ slopes
        squared += np.sum(w * residual**2)
        energy += np.sum(w * flat[held] ** 2)
    assert fit.cv_error_ == pytest.approx(np.sqrt(squared / energy), rel=0.03)


def test_the_training_error_on_spread_frames_is_the_whole_sets():
    """The export's training E on at most ``most`` evenly spread frames: the same figure,
    within a few percent, as on every frame (and exactly it when there are fewer)."""
    x, y, groups, _ = linear_data(frames=600, features=8, noise=0.3)
    sums = sums_of(x, y, groups)
    model = LinearTransferFit(ridge=0.1).fit(sums).model()
    whole = sketched_error(model, sums, most=None)
    assert sketched_error(model, sums, most=600) == whole
    assert abs(sketched_error(model, sums, most=200) / whole - 1) < 0.05
    assert sketched_error(model, sums, most=2) != whole  # it does measure on fewer
