"""The training frames folded as they are baked: the sums of whole frames, runs merged in
order, and a cluster's export byte for byte the local one."""

import numpy as np
import pytest

from artprt.exporter import load_character, training
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache
from artprt.exporter.export import ExportOptions, export, sample_features
from artprt.exporter.fit import FitSums
from artprt.exporter.frames import parse_clip_list, select_samples
from artprt.exporter.joint_frames import to_joint_frames
from artprt.runtime.features import PoseFeatures
from artprt.samples.sample_character import SAMPLE_PATH

SETTINGS = BakeSettings(rays=16)


@pytest.fixture(scope="module")
def sample():
    character = load_character(SAMPLE_PATH)
    frames = select_samples(character, parse_clip_list("walk,wave"), fps=8.0)
    features = sample_features(character, PoseFeatures(character.skeleton), frames)
    return character, frames, features


def _blas_threads():
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def _sums(character, frames, features):
    return FitSums(features, [f.clip for f in frames], character.mesh.vertex_count, 4, components=8)


def test_folding_runs_as_they_are_baked_gives_the_sums_of_the_whole_transfer(sample, monkeypatch):
    character, frames, features = sample
    monkeypatch.setattr(training, "FOLD_FRAMES", 7)  # several runs, the last one short
    baked = bake(character, frames, SETTINGS, jobs=2, progress=False).transfer
    folded = _sums(character, frames, features)
    threads = _blas_threads()
    fold = training.fold_training(character, frames, folded, SETTINGS, joint_frames=True, jobs=2, progress=False)
    assert _blas_threads() == threads  # the bake's one BLAS thread ends with it
    whole = _sums(character, frames, features)
    for index, transfer in enumerate(to_joint_frames(character, frames, baked, np.empty(baked.shape))):
        whole.add(index, transfer)
    whole.finished()
    np.testing.assert_allclose(folded.finished().moments, whole.moments, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(folded.sketches, whole.sketches, rtol=1e-9, atol=1e-9)
    assert folded.sum_yy == pytest.approx(whole.sum_yy, rel=1e-9)
    np.testing.assert_allclose(fold.mean_transfer, baked.mean(axis=0), rtol=1e-5, atol=1e-6)  # character frame
    assert fold.rays_traced == len(frames) * character.mesh.vertex_count * SETTINGS.rays


def test_a_frame_outside_a_run_or_added_twice_is_refused(sample):
    character, frames, features = sample
    part = _sums(character, frames, features).part([0, 1])
    transfer = np.zeros((character.mesh.vertex_count, 16), dtype=np.float32)
    part.add(0, transfer)
    with pytest.raises(ValueError, match="added already"):
        part.add(0, transfer)
    with pytest.raises(ValueError, match="not one of"):
        part.add(2, transfer)


def test_an_export_on_a_cluster_of_two_workers_writes_the_local_bytes(sample, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(training, "FOLD_FRAMES", 16)
    options = ExportOptions(train=parse_clip_list("walk,wave"), validate=parse_clip_list("reach@0:0.3"), fps=8.0,
                            rays=16, validate_rays=16, augment=24)
    local = export(SAMPLE_PATH, tmp_path / "local.prt", options, jobs=2, progress=False)
    cache = BakeCache(tmp_path / "cache")  # a few runs cached here, the rest baked and folded on the workers
    bake(load_character(SAMPLE_PATH), sample[1][:20], SETTINGS, cache=cache, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = export(SAMPLE_PATH, tmp_path / "remote.prt", options, executor=client.get_executor(), cache=cache,
                        progress=False)
    assert (tmp_path / "remote.prt").read_bytes() == (tmp_path / "local.prt").read_bytes()
    assert remote["validation_error"] == local["validation_error"]
    assert local["training_frames"] > 3 * 16  # four runs or more
