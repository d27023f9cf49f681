"""The error of EVALUATION.md, which every quality figure of artprt reports."""

import math

import numpy as np


def band_weights(order):
    """w_l = 1 / (l + 1)² for each of the order² coefficients: the expected shading
    weight of band l under distant light whose SH amplitude falls as 1 / (l + 1)."""
    l = np.repeat(np.arange(order), 2 * np.arange(order) + 1)
    return 1.0 / (l + 1.0) ** 2


def coefficient_weights(count):
    """:func:`band_weights` for ``count`` = order² coefficients."""
    order = math.isqrt(count)
    if order * order != count:
        raise ValueError(f"{count} SH coefficients is not a square")
    return band_weights(order)


def weighted_squares(estimate, truth):
    """(Σ w (T̂ − T*)², Σ w T*²): the two sums of E, which add over batches of frames."""
    estimate, truth = np.asarray(estimate, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    w = coefficient_weights(truth.shape[-1])
    return float(np.sum(w * (estimate - truth) ** 2)), float(np.sum(w * truth**2))


def transfer_error(estimate, truth):
    """E = sqrt(Σ w_l (T̂ − T*)² / Σ w_l T*²) over every frame, vertex and coefficient:
    the relative RMS error of shaded radiance under random ordinary lighting."""
    squared, energy = weighted_squares(estimate, truth)
    return float(np.sqrt(squared / energy))
