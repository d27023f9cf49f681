"""Baking: per-vertex SH-projected, cosine-weighted visibility, traced with Embree.

T_i,k = ∫ V_i(ω) max(0, n_i·ω) Y_k(ω) dω is estimated with N cosine-distributed rays
about the vertex normal: T_i,k ≈ π/N Σ_j V_i(ω_j) Y_k(ω_j). The N directions are one
low-discrepancy set in each vertex's tangent frame, so the projection is one matrix
product in that frame (visibility × the set's SH) followed by one SH rotation per
vertex into the character frame, done from the frame's Euler angles.

Rays start at the vertex moved along its normal by ``offset`` × the posed bounding-box
diagonal (1e-4 by default), far enough to clear the vertex's own triangles in float32
and too little to skip a real occluder. A convex mesh is therefore fully open.
"""

import time
from collections import OrderedDict
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass
from math import pi, sqrt

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from threadpoolctl import threadpool_limits

from ..format.atomic import atomic_file
from ..preview.progress import progress_bar
from ..runtime.sh import MAX_ORDER, rotate_sh, sh_basis
from .bake_cache import sample_key, settings_digest
from .frames import pose_of
from .options import OptionError, one_of, whole

DIRECTION_SCHEMES = ("shared", "rotated")
CHUNK_RAYS = 1 << 18  # rays per traced chunk: bounds memory (~8 MB per thread) at any size
MAX_RAYS = 1 << 16  # so that a chunk always holds whole vertices
MAX_SEED = 2**63 - 1  # what the saved bake's int64 holds
AHEAD = 32  # finished frames a stream holds at most while an earlier one is traced
_NOT_OCCLUDED = -1  # embreex's OCCLUDED answer for a ray that reaches the environment
_GOLDEN = (sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class BakeSettings:
    """What a baked frame depends on besides the posed mesh (all of it is in the cache key).

    ``directions``: ``"shared"`` uses one direction set in every vertex's tangent frame
    (built from the normal alone); ``"rotated"`` also turns each vertex's set about its
    normal by a random angle drawn per vertex and per frame. Both have the same error on
    one frame; the rotated set's noise is independent from frame to frame, so it
    averages out over frames (docs/NOTEBOOK.md, "Ray directions"): the default.
    """

    order: int = 4
    rays: int = 256
    seed: int = 0
    directions: str = "rotated"
    offset: float = 1e-4

    def __post_init__(self):  # plain ints, so the cache key is too
        object.__setattr__(self, "order", whole("order", self.order, 1, MAX_ORDER))
        object.__setattr__(self, "rays", whole("rays", self.rays, 1, MAX_RAYS))
        object.__setattr__(self, "seed", whole("seed", self.seed, 0, MAX_SEED))
        one_of("directions", self.directions, DIRECTION_SCHEMES)
        if not 0.0 <= self.offset < 0.01:
            raise OptionError("offset", f"must be in [0, 0.01) of the diagonal, got {self.offset!r}")

    @property
    def coefficients(self):
        return self.order * self.order

    def as_dict(self):
        return asdict(self)


def hemisphere_directions(count, seed):
    """``count`` cosine-distributed unit directions about +z, deterministic for ``seed``.

    A Fibonacci (rank-1) lattice in the unit square, shifted toroidally by the seed,
    mapped to the disk and lifted to the hemisphere (Malley): low discrepancy for any
    count, density cos θ / π.
    """
    shift = np.random.default_rng(seed).random(2)
    k = np.arange(count)
    u = ((k + 0.5) / count + shift[0]) % 1.0
    v = (k * _GOLDEN + shift[1]) % 1.0
    r, phi = np.sqrt(u), 2.0 * pi * v
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u)], axis=-1)


def frame_angles(normals, azimuths=None):
    """ZYZ Euler angles (α, β, γ) of each vertex's tangent frame Rz(α)·Ry(β)·Rz(γ).

    α and β put the frame's z axis on the normal (spherical coordinates: the tangent
    follows ∂/∂θ, smooth away from the poles); γ = ``azimuths`` turns the set about the
    normal. Baking in Euler angles lets the SH rotation skip any decomposition.
    """
    alpha = np.arctan2(normals[:, 1], normals[:, 0])
    beta = np.arccos(np.clip(normals[:, 2], -1.0, 1.0))
    gamma = np.zeros_like(alpha) if azimuths is None else np.asarray(azimuths, dtype=np.float64)
    return alpha, beta, gamma


def tangent_bases(alpha, beta, gamma):
    """The frames Rz(α)·Ry(β)·Rz(γ) ``(V, 3, 3)``: columns tangent, bitangent, normal."""
    ca, sa, cb, sb, cg, sg = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    first = np.stack([ca * cb, sa * cb, -sb], axis=-1)  # Rz(α)·Ry(β) x̂
    second = np.stack([-sa, ca, np.zeros_like(sa)], axis=-1)  # Rz(α)·Ry(β) ŷ
    normal = np.stack([ca * sb, sa * sb, cb], axis=-1)
    tangent = cg[:, None] * first + sg[:, None] * second
    bitangent = cg[:, None] * second - sg[:, None] * first
    return np.stack([tangent, bitangent, normal], axis=-1)


def _unit_normals(normals):
    n = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    usable = length[:, 0] > 0  # False for zero and NaN lengths alike
    out = np.divide(n, length, out=np.zeros_like(n), where=usable[:, None])
    out[~usable] = (0.0, 0.0, 1.0)  # a degenerate vertex still gets a frame
    return out


class SampleTracer:
    """One posed frame in an Embree scene, traced in chunks of vertices.

    Chunks are fixed by the vertex count and the ray count alone, and any number of
    threads may trace them at once: the result never depends on how they are scheduled.
    """

    def __init__(self, positions, normals, triangles, settings, frame_seed=0):
        self.settings = settings
        positions = np.ascontiguousarray(positions, dtype=np.float32)
        normals = _unit_normals(normals)
        count = len(positions)
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, positions, np.ascontiguousarray(triangles, dtype=np.int32))
        diagonal = float(np.linalg.norm(positions.max(0) - positions.min(0))) if count else 0.0
        self.origins = (positions + settings.offset * diagonal * normals).astype(np.float32)
        azimuths = None
        if settings.directions == "rotated":
            azimuths = np.random.default_rng([settings.seed, frame_seed]).uniform(0, 2 * pi, count)
        self.angles = frame_angles(normals, azimuths)
        self.frames = tangent_bases(*self.angles)
        self.local = hemisphere_directions(settings.rays, settings.seed).astype(np.float32)
        self.local_sh = (sh_basis(self.local.astype(np.float64), settings.order)
                         * (pi / settings.rays)).astype(np.float32)
        step = max(1, CHUNK_RAYS // settings.rays)
        self.chunks = [(lo, min(lo + step, count)) for lo in range(0, count, step)]
        if count:  # build the BVH now, before threads share the scene
            self.scene.run(self.origins[:1], self.origins[:1] * 0 + 1, query="OCCLUDED")

    @property
    def vertex_count(self):
        return len(self.origins)

    def rays(self, chunk):
        """Origins and directions ``(rays × vertices, 3)`` float32 of a chunk, ray-major."""
        lo, hi = chunk
        frames = self.frames[lo:hi].astype(np.float32)
        basis = frames.transpose(2, 0, 1).reshape(3, -1)  # [c, v·3 + r] = frames[v, r, c]
        directions = (self.local @ basis).reshape(-1, 3)
        origins = np.broadcast_to(self.origins[lo:hi], (self.settings.rays, hi - lo, 3))
        return np.ascontiguousarray(origins).reshape(-1, 3), directions

    def project(self, chunk, occlusion):
        """Transfer ``(vertices, n²)`` float32 of a chunk from embreex's OCCLUDED answers."""
        lo, hi = chunk
        visible = (occlusion.reshape(self.settings.rays, hi - lo) == _NOT_OCCLUDED)
        local = visible.astype(np.float32).T @ self.local_sh
        alpha, beta, gamma = (a[lo:hi] for a in self.angles)
        return rotate_sh(local.astype(np.float64), None, self.settings.order,
                         angles=(alpha, beta, gamma)).astype(np.float32)

    def trace(self, chunk):
        origins, directions = self.rays(chunk)
        return self.project(chunk, self.scene.run(origins, directions, query="OCCLUDED"))

    def assemble(self, parts):
        """The frame's transfer ``(V, n²)`` from its chunks' results, in chunk order."""
        if not parts:
            return np.zeros((0, self.settings.coefficients), dtype=np.float32)
        return np.concatenate(parts)


def trace_sample(positions, normals, triangles, settings, frame_seed=0):
    """Transfer ``(V, n²)`` float32 of one posed frame, its chunks one after another.

    A plain function of its arguments, so an executor on another machine can run it.
    """
    tracer = SampleTracer(positions, normals, triangles, settings, frame_seed)
    return tracer.assemble([tracer.trace(chunk) for chunk in tracer.chunks])


def key_seed(key):
    return int(key[:16], 16)


@dataclass
class BakeResult:
    """Transfer of every frame (frames × vertices × n², float32, character frame)."""

    transfer: np.ndarray
    times: np.ndarray
    clips: list
    settings: BakeSettings
    rays_traced: int = 0
    seconds: float = 0.0
    cached_frames: int = 0  # frames read from the cache
    repeated_frames: int = 0  # frames whose pose came earlier in the same bake

    @property
    def rays_per_second(self):
        return self.rays_traced / self.seconds if self.seconds > 0 else 0.0

    def save(self, path):
        """Write the ``.npz`` (arrays only, loadable without pickle), atomically."""
        with atomic_file(path) as handle:
            np.savez(handle, transfer=self.transfer, times=self.times, clips=np.array(self.clips, dtype=str),
                     rays_traced=np.int64(self.rays_traced), seconds=np.float64(self.seconds),
                     cached_frames=np.int64(self.cached_frames),
                     repeated_frames=np.int64(self.repeated_frames), order=np.int64(self.settings.order),
                     rays=np.int64(self.settings.rays), seed=np.int64(self.settings.seed),
                     directions=np.array(self.settings.directions),
                     offset=np.float64(self.settings.offset))


def posed_samples(character, frames):
    """Skinned positions and normals ``(V, 3)`` float32 of each frame, in its character frame."""
    rig, pose = character.rig.clone(), character.skeleton.rest_pose()
    for frame in frames:
        pose_of(character, frame, pose)
        positions, normals = rig.skin(pose)
        to_scene = rig.character_frame(pose)
        rotation, origin = to_scene[:3, :3], to_scene[:3, 3]
        yield ((positions - origin) @ rotation).astype(np.float32), (normals @ rotation).astype(np.float32)


def bake(character, frames, settings, *, jobs=1, executor=None, cache=None, progress=True):
    """Bake ``frames`` of ``character``, reusing and filling ``cache`` (a BakeCache):
    every frame's transfer in one array (:class:`BakedSamples` streams them instead).

    Local threads (``jobs``) trace the chunks of a few frames at a time; an ``executor``
    (a ``concurrent.futures.Executor``, a Dask client's included) bakes whole frames
    instead. Both give the same bytes. Interrupting keeps every frame already stored.
    """
    shape = (len(frames), character.mesh.vertex_count, settings.coefficients)
    transfer = np.empty(shape, dtype=np.float32)
    stream = BakedSamples(character, frames, settings, jobs=jobs, executor=executor, cache=cache, progress=progress,
                         recall=lambda index: transfer[index])
    with one_blas_thread():
        for index, frame_transfer in stream:
            transfer[index] = frame_transfer
    return BakeResult(transfer, np.array([f.time for f in frames]), [f.clip for f in frames], settings,
                      stream.rays_traced, stream.seconds, stream.cached_frames, stream.repeated_frames)


def one_blas_thread():
    """The context a bake runs in: its projections are small BLAS products, and BLAS
    threads would only fight the tracers (and a fold gets the same bytes everywhere)."""
    return threadpool_limits(limits=1, user_api="blas")


class BakedSamples:
    """The frames of a bake one at a time, in their order, as ``(index, transfer (V, n²))``:
    what needs every frame once (the fit's sums) never holds them all.

    Iterate once, inside :func:`one_blas_thread`; the counts (``rays_traced``,
    ``cached_frames``, ``repeated_frames``) and ``seconds`` are the bake's when it ends.
    At most ``AHEAD`` finished frames wait for an earlier one. A pose that comes back (a
    looped clip) is traced once while it is in flight, waiting, in the cache or
    ``recall``-ed (index of an earlier frame already given -> transfer), and traced again
    otherwise (to the same bytes: its rays are seeded by its key).
    """

    def __init__(self, character, frames, settings, *, jobs=1, executor=None, cache=None, progress=True,
                 recall=None):
        self.character, self.frames, self.settings = character, frames, settings
        self.jobs, self.executor, self.cache, self.progress, self.recall = jobs, executor, cache, progress, recall
        self.rays_traced = self.cached_frames = self.repeated_frames = 0
        self.seconds = 0.0

    def __iter__(self):
        start = time.perf_counter()
        settings, cache = self.settings, self.cache
        triangles = np.ascontiguousarray(self.character.mesh.triangles, dtype=np.int32)
        vertex_count = self.character.mesh.vertex_count
        shape = (vertex_count, settings.coefficients)
        digest = settings_digest(settings, triangles)
        runner = (_ExecutorFrames(self.executor, triangles, settings) if self.executor is not None
                  else _ThreadedFrames(self.jobs, triangles, settings))
        bar = progress_bar(len(self.frames), "bake", "frame", enabled=self.progress)
        done, first_of, following = {}, {}, {}  # finished, not yet given; each key's first frame; repeats in flight

        def finish(index, key, frame_transfer):
            if cache is not None:
                cache.store(key, frame_transfer)
            self.rays_traced += vertex_count * settings.rays
            for frame in [index] + following.pop(key, []):
                done[frame] = frame_transfer
                bar.update()
            bar.set_postfix_str(f"{self.rays_traced / (time.perf_counter() - start) / 1e6:.2f} Mrays/s")

        try:
            given = 0
            for index, (positions, normals) in enumerate(posed_samples(self.character, self.frames)):
                key = sample_key(digest, positions, normals)
                stored = None
                if key in first_of:
                    self.repeated_frames += 1
                    if key in following:
                        following[key].append(index)
                        continue
                    first = first_of[key]
                    stored = done.get(first)  # finished, not yet given
                    if stored is None and self.recall is not None and first < given:
                        stored = self.recall(first)
                    if stored is None and cache is not None:
                        stored = cache.load(key, shape)
                else:
                    first_of[key] = index
                    stored = cache.load(key, shape) if cache is not None else None
                    self.cached_frames += stored is not None
                if stored is None:
                    while runner.full():
                        finish(*runner.next_done())
                    runner.submit(index, key, positions, normals)
                    following[key] = []
                else:
                    done[index] = stored
                    bar.update()
                while given not in done and len(done) >= AHEAD and runner.pending():  # hold few frames
                    finish(*runner.next_done())
                while given in done:
                    yield given, done.pop(given)
                    given += 1
            while runner.pending():
                finish(*runner.next_done())
                while given in done:
                    yield given, done.pop(given)
                    given += 1
        finally:
            runner.close()
            bar.close()
        self.seconds = time.perf_counter() - start


class _ThreadedFrames:
    """Chunks of frames on a local thread pool, a frame or two ahead so that no thread
    waits at a frame boundary; frames finish in the order they were submitted."""

    def __init__(self, jobs, triangles, settings):
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs!r}")
        self.pool = ThreadPoolExecutor(jobs, thread_name_prefix="artprt-bake")
        self.triangles, self.settings = triangles, settings
        self.window = jobs + 1
        self.frames = OrderedDict()

    def full(self):
        return len(self.frames) >= self.window

    def pending(self):
        return bool(self.frames)

    def submit(self, index, key, positions, normals):
        tracer = SampleTracer(positions, normals, self.triangles, self.settings, key_seed(key))
        self.frames[index] = key, tracer, [self.pool.submit(tracer.trace, c) for c in tracer.chunks]

    def next_done(self):
        index, (key, tracer, futures) = self.frames.popitem(last=False)
        return index, key, tracer.assemble([f.result() for f in futures])

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _ExecutorFrames:
    """Whole frames on any executor, a bounded number in flight."""

    def __init__(self, executor, triangles, settings, window=16):
        self.executor, self.triangles, self.settings = executor, triangles, settings
        self.window = window
        self.futures = {}

    def full(self):
        return len(self.futures) >= self.window

    def pending(self):
        return bool(self.futures)

    def submit(self, index, key, positions, normals):
        future = self.executor.submit(trace_sample, positions, normals, self.triangles,
                                      self.settings, key_seed(key))
        self.futures[future] = index, key

    def next_done(self):
        done, _ = wait(self.futures, return_when=FIRST_COMPLETED)
        future = min(done, key=lambda f: self.futures[f][0])
        index, key = self.futures.pop(future)
        return index, key, future.result()

    def close(self):
        for future in self.futures:
            future.cancel()
