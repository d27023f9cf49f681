"""The baker on real characters against an independent Monte-Carlo baker (EVALUATION.md)."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake, posed_samples
from artprt.exporter.frames import PoseSample
from artprt.exporter.metrics import transfer_error
from helpers import shared_asset
from sh_reference import monte_carlo_transfer
from sh_reference import energies


@pytest.mark.parametrize("name, clip, time", [
    ("Fox.glb", "Walk", 0.3), ("RobotExpressive.glb", "Dance", 1.0), ("BrainStem.glb", "animation_0", 10.0)])
def test_transfer_agrees_with_an_independent_baker(name, clip, time):
    character = load_character(shared_asset(name))
    frame = [PoseSample(clip, time)]
    ours = bake(character, frame, BakeSettings(rays=1024), jobs=2, progress=False).transfer[0]
    positions, normals = next(posed_samples(character, frame))
    vertices = np.random.default_rng(0).choice(len(positions), 600, replace=False)
    references = [monte_carlo_transfer(positions, normals, character.mesh.triangles, vertices, 4, 2048, seed=s)
                  for s in (1, 2)]
    reference = (references[0] + references[1]) / 2  # 4096 rays in all
    assert transfer_error(ours[vertices], reference) <= 0.04
    # rotation-invariant band energies, with the reference's own noise energy taken out
    noise = energies(references[0] - references[1], 4).sum(0) / 4
    expected = energies(reference, 4).sum(0) - noise
    np.testing.assert_allclose(energies(ours[vertices], 4).sum(0), expected, rtol=0.03)
    np.testing.assert_allclose(ours[vertices, 0].sum(), reference[:, 0].sum(), rtol=0.005)
