"""The error of EVALUATION.md, which every quality figure of artprt reports."""

import numpy as np


def band_weights(order):
    """w_l = 1 / (l + 1)² for each of the order² coefficients: the expected shading
    weight of band l under distant light whose SH amplitude falls as 1 / (l + 1)."""
    l = np.repeat(np.arange(order), 2 * np.arange(order) + 1)
    return 1.0 / (l + 1.0) ** 2


def transfer_error(estimate, truth):
    """E = sqrt(Σ w_l (T̂ − T*)² / Σ w_l T*²) over every frame, vertex and coefficient:
    the relative RMS error of shaded radiance under random ordinary lighting."""
    estimate, truth = np.asarray(estimate, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    w = band_weights(int(round(np.sqrt(truth.shape[-1]))))
    return float(np.sqrt(np.sum(w * (estimate - truth) ** 2) / np.sum(w * truth**2)))
