"""Independent references for the SH code and the baker: scipy's SH, plain Monte Carlo."""

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from scipy.special import sph_harm_y


def scipy_real_sh(directions, order):
    """Real SH without the Condon–Shortley phase, from scipy's complex SH (which has it)."""
    x, y, z = directions.T
    theta, phi = np.arccos(np.clip(z, -1, 1)), np.arctan2(y, x)
    out = np.empty((len(directions), order * order))
    for l in range(order):
        for m in range(-l, l + 1):
            c = sph_harm_y(l, abs(m), theta, phi)
            if m == 0:
                value = c.real
            else:
                value = np.sqrt(2) * (-1) ** m * (c.real if m > 0 else c.imag)
            out[:, l * l + l + m] = value
    return out


def monte_carlo_transfer(positions, normals, triangles, vertices, order, rays, seed=0):
    """Transfer of ``vertices`` by i.i.d. cosine-distributed rays and scipy's SH:
    no lattice, no tangent-frame formula, no SH rotation shared with the baker."""
    rng = np.random.default_rng(seed)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, positions.astype(np.float32), triangles.astype(np.int32))
    diagonal = np.linalg.norm(positions.max(0) - positions.min(0))
    out = np.empty((len(vertices), order * order))
    for row, i in enumerate(vertices):
        n = normals[i] / np.linalg.norm(normals[i])
        helper = rng.normal(size=3)
        t = np.cross(n, helper)
        t /= np.linalg.norm(t)
        b = np.cross(n, t)
        u, v = rng.random(rays), rng.random(rays)
        r, phi = np.sqrt(u), 2 * np.pi * v
        d = (r * np.cos(phi))[:, None] * t + (r * np.sin(phi))[:, None] * b + np.sqrt(1 - u)[:, None] * n
        origins = np.tile(positions[i] + 1e-4 * diagonal * n, (rays, 1)).astype(np.float32)
        open_ = scene.run(origins, d.astype(np.float32), query="OCCLUDED") == -1
        out[row] = np.pi / rays * (open_ @ scipy_real_sh(d, order))
    return out


def energies(transfer, order):
    """Rotation-invariant energy per band."""
    return np.stack([np.sum(transfer[..., l * l:(l + 1) ** 2] ** 2, -1) for l in range(order)], -1)
