"""The training frames baked and folded into the fit's sums as they come, so that no
stage holds every frame's transfer: an export's memory does not grow with its frames,
and a cluster's workers fold the frames where they bake them.

Frames are folded in runs of ``FOLD_FRAMES``, each run into sums of its own from zero,
and the runs are merged in their order: the same sums to the bit, and so the same
asset, on one machine or on a cluster of any size.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..preview.progress import progress_bar
from .bake import BakedSamples, key_seed, one_blas_thread, posed_samples, trace_sample
from .bake_cache import sample_key, settings_digest
from .joint_frames import JointFrameTurn
from .stages import stage_clock

FOLD_FRAMES = 128  # frames per run: a run's sums weigh what (components + 1) frames do, so runs are larger
IN_FLIGHT = 32  # runs out on a cluster at once (a Dask cluster keeps their sums until they are merged)


@dataclass
class TrainingFold:
    """What the training frames gave: the fit's sums, their transfer summed in the
    character frame (for the mean-transfer baseline) and the bake's counts."""

    sums: object
    character_sum: np.ndarray
    rays_traced: int = 0
    cached_frames: int = 0

    @property
    def mean_transfer(self):
        return self.character_sum / max(self.sums.count, 1)


def fold_run(character, frames, part, transfers, joint_frames, times=None, prior=None):
    """Fold one run's transfers (in the order of ``frames``, the run's) into ``part``
    (``fit.SampleSums``), less what ``prior`` (``prior.PriorTransfers``) gives each
    frame; returns it and the run's whole transfer summed in the character frame."""
    stage = stage_clock(times)
    turn = JointFrameTurn(character) if joint_frames else None
    total = np.zeros((character.mesh.vertex_count, part.order ** 2))
    with one_blas_thread():  # the same bytes on every machine
        for index, frame, transfer in zip(part.indices, frames, transfers):
            with stage("sums"):
                total += transfer
            whole = None
            if prior is not None:
                with stage("prior"):
                    whole, transfer = transfer, transfer - prior(frame)
            if turn is not None:
                with stage("joint frames"):
                    transfer = turn(frame, transfer)
            with stage("sums"):
                part.add(index, transfer, reference=whole)
        with stage("sums"):
            return part.flush(), total


def bake_and_fold_run(character, frames, part, settings, joint_frames, prior=None):
    """A worker's task: bake a run's frames and fold them (a plain function of its
    arguments, so that a cluster can run it); only the sums come back."""
    triangles = np.ascontiguousarray(character.mesh.triangles, dtype=np.int32)
    digest = settings_digest(settings, triangles)
    transfers = (trace_sample(positions, normals, triangles, settings,
                             key_seed(sample_key(digest, positions, normals)))
                 for positions, normals in posed_samples(character, frames))
    return fold_run(character, frames, part, transfers, joint_frames, prior=prior)


def fold_training(character, frames, sums, settings, *, joint_frames, jobs=1, executor=None, cache=None,
                  progress=True, times=None, prior=None):
    """Bake ``frames`` and fold them into ``sums`` (``fit.FitSums``, empty), run by run,
    less ``prior``'s transfer of each (``prior.PriorTransfers``, or None): here through
    the threaded bake and the cache, or with an ``executor`` on its workers (a run whose
    frames are all in the cache is folded here). Returns a TrainingFold."""
    runs = _runs(len(frames))
    fold = TrainingFold(sums, np.zeros((character.mesh.vertex_count, settings.coefficients)))
    with one_blas_thread():
        if executor is None:
            _fold_here(character, frames, runs, fold, settings, joint_frames, jobs, cache, progress, times, prior)
        else:
            _fold_on_cluster(character, frames, runs, fold, settings, joint_frames, executor, cache, progress, times,
                             prior)
    return fold


def fold_transfer(character, frames, transfer, sums, *, joint_frames, times=None, prior=None):
    """Fold ``transfer`` ``(N, V, n²)``, baked already and in memory, into ``sums`` as
    :func:`fold_training` folds a bake (the same runs, the same sums)."""
    with one_blas_thread():
        for run in _runs(len(frames)):
            part, _ = fold_run(character, [frames[i] for i in run], sums.part(run), transfer[run[0]:run[-1] + 1],
                               joint_frames, times, prior)
            with stage_clock(times)("sums"):
                sums.merge(part)
    return sums


def _runs(count):
    """The runs of frame indices that are folded into sums of their own."""
    return [np.arange(lo, min(lo + FOLD_FRAMES, count)) for lo in range(0, count, FOLD_FRAMES)]


def _fold_here(character, frames, runs, fold, settings, joint_frames, jobs, cache, progress, times, prior):
    stage = stage_clock(times)
    stream = BakedSamples(character, frames, settings, jobs=jobs, cache=cache, progress=progress)
    transfers = (transfer for _, transfer in stream)
    with stage("bake"):
        for run in runs:
            run_frames = [frames[i] for i in run]
            part, total = fold_run(character, run_frames, fold.sums.part(run),
                                   (next(transfers) for _ in run), joint_frames, times, prior)
            with stage("sums"):
                fold.sums.merge(part)
                fold.character_sum += total
        for _ in transfers:  # the stream's end: its counts
            pass
    fold.rays_traced, fold.cached_frames = stream.rays_traced, stream.cached_frames


def _fold_on_cluster(character, frames, runs, fold, settings, joint_frames, executor, cache, progress, times, prior):
    """Runs to the executor's workers, up to IN_FLIGHT at once, merged oldest first: with
    a Dask client this machine holds one run's sums at a time, the others waiting on the
    workers (a local executor brings each back when it ends). A run whose frames are all
    in the cache is folded here, from the cache, when its turn comes."""
    stage = stage_clock(times)
    digest = settings_digest(settings, np.ascontiguousarray(character.mesh.triangles, dtype=np.int32))
    keys = [sample_key(digest, p, n) for p, n in posed_samples(character, frames)] if cache is not None else None
    bar = progress_bar(len(frames), "bake and fold", "frame", enabled=progress)
    queue = deque()  # (run, its future on the cluster, or None: folded here)

    def merge_oldest():
        run, future = queue.popleft()
        if future is None:
            cached = BakedSamples(character, [frames[i] for i in run], settings, cache=cache, progress=False)
            transfers = iter(cached)
            part, total = fold_run(character, [frames[i] for i in run], fold.sums.part(run),
                                   (transfer for _, transfer in transfers), joint_frames, times, prior)
            transfers.close()
            fold.cached_frames += cached.cached_frames
        else:
            part, total = future.result()
        with stage("sums"):
            fold.sums.merge(part)
            fold.character_sum += total
        bar.update(len(run))

    try:
        with stage("bake"):
            for run in runs:
                if cache is not None and all(cache.has(keys[i]) for i in run):  # nothing to send away
                    queue.append((run, None))
                else:
                    queue.append((run, executor.submit(bake_and_fold_run, character, [frames[i] for i in run],
                                                       fold.sums.part(run), settings, joint_frames, prior)))
                    fold.rays_traced += len(run) * character.mesh.vertex_count * settings.rays
                while len(queue) > IN_FLIGHT or (queue and queue[0][1] is None):
                    merge_oldest()
            while queue:
                merge_oldest()
    finally:
        for _, future in queue:
            if future is not None:
                future.cancel()
        bar.close()
