"""artprt evaluate: its errors are EVALUATION.md's E recomputed independently, its
baselines behave as their definitions say, its dynamic poses are seeded and new, and
its report is whole and self-contained."""

import base64
import json
import re

import imageio.v3 as iio
import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache
from artprt.exporter.baselines import ambient_occlusion
from artprt.exporter.evaluate import EvaluateOptions, EvaluationError, dynamic_samples, evaluate
from artprt.exporter.frames import PoseSample, parse_clip_list, select_samples
from artprt.exporter.metrics import transfer_error
from artprt.runtime import Character
from artprt.runtime.features import PoseFeatures
from artprt.runtime.sh import clamped_cosine
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import artprt

HELD_OUT = "crouch@50%:100%"
GT_RAYS = 96


@pytest.fixture(scope="module")
def evaluation(sample_asset, tmp_path_factory):
    asset, cache = sample_asset
    folder = tmp_path_factory.mktemp("evaluation") / "report"
    options = EvaluateOptions(held_out=parse_clip_list(HELD_OUT), dynamic=6, gt_rays=GT_RAYS, train_frames=8,
                              speed_frames=20, jobs=2, cache=BakeCache(cache), progress=False)
    return evaluate(SAMPLE_PATH, asset, folder, options), folder, asset, cache


def test_held_out_error_is_the_asset_transfer_against_its_own_bake(evaluation):
    report, _, asset, cache = evaluation
    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list(HELD_OUT))
    truth = bake(source, frames, BakeSettings(rays=GT_RAYS), jobs=2, cache=BakeCache(cache), progress=False).transfer
    character = Character.load(asset)
    estimate = np.array([character.transfer(character.clips[f.clip].sample(f.time)) for f in frames])
    assert report["frames"]["held_out"] == len(frames)
    assert report["methods"]["artprt"]["held_out"]["error"] == pytest.approx(transfer_error(estimate, truth), rel=1e-5)


def test_noise_is_the_training_bake_against_ground_truth(evaluation):
    report, _, _, cache = evaluation
    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list("walk,wave,crouch@0%:50%"))
    picked = [frames[i] for i in np.unique(np.round(np.linspace(0, len(frames) - 1, 8)).astype(int))]  # 8, spread
    low, high = (bake(source, picked, BakeSettings(rays=r), jobs=2, cache=BakeCache(cache), progress=False).transfer
                 for r in (32, GT_RAYS))
    assert report["noise"] == {"rays": 32, "error": pytest.approx(transfer_error(low, high), rel=1e-5)}
    assert 0.02 < report["noise"]["error"] < report["methods"]["unshadowed"]["training"]["error"]


def test_baselines_order_as_their_capacity_says(evaluation):
    methods = evaluation[0]["methods"]

    def error(name, set_name="training"):
        return methods[name][set_name]["error"]

    assert error("unshadowed") > error("static_ao") > error("dynamic_ao")  # occlusion helps; a pose-aware one more
    assert error("linear") < error("pca_8_22") < error("mean")
    assert error("linear", "held_out") < error("mean", "held_out") < error("unshadowed", "held_out")
    sizes = [methods[name]["model_bytes"] for name in ("linear", "pca_15_500", "pca_8_22")]
    assert sizes == sorted(sizes, reverse=True)
    assert methods["pca_8_22"]["components"] == [8, 22]


def test_ambient_occlusion_of_an_open_vertex_is_one():
    normals = np.random.default_rng(1).normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    np.testing.assert_allclose(ambient_occlusion(clamped_cosine(normals, 4)), 1.0, rtol=1e-6)


def test_dynamic_poses_are_seeded_and_held_by_no_clip():
    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list("walk,wave"))
    features = PoseFeatures(source.skeleton)

    def vectors(poses):
        return np.array([features.compute(f.pose) for f in poses])

    first, again, other = (dynamic_samples(source, frames, 8, seed) for seed in (0, 0, 1))
    np.testing.assert_array_equal(vectors(first), vectors(again))
    assert not np.allclose(vectors(first), vectors(other))
    pose = source.skeleton.rest_pose()
    seen = np.array([features.compute(source.clip(f.clip).sample(f.time, out=pose)) for f in frames])
    nearest = np.min(np.linalg.norm(vectors(first)[:, None] - seen[None], axis=2), axis=1)
    assert np.all(nearest > 1e-3)
    assert [f.label.split()[0] for f in first] == ["blend", "joints"] * 4
    assert {f.clip for f in first} == {"dynamic"}


def test_walks_stay_within_each_joints_observed_range_and_are_not_the_augmenters_poses():
    from scipy.spatial.transform import Rotation

    from artprt.exporter.frames import walk_samples

    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list("walk,wave"))
    walks, again = walk_samples(source, frames, 12, 3), walk_samples(source, frames, 12, 3)
    np.testing.assert_array_equal([w.pose.rotation for w in walks], [w.pose.rotation for w in again])
    seen = np.stack([source.clip(f.clip).sample(f.time).rotation for f in frames], axis=1)  # (joints, frames, 4)
    walked = np.stack([w.pose.rotation for w in walks], axis=1)
    for joint in range(len(seen)):
        mean = Rotation.from_quat(seen[joint]).mean()
        observed = (mean.inv() * Rotation.from_quat(seen[joint])).as_rotvec()
        visited = (mean.inv() * Rotation.from_quat(walked[joint])).as_rotvec()
        assert np.all(visited >= observed.min(axis=0) - 1e-9) and np.all(visited <= observed.max(axis=0) + 1e-9)
    features = PoseFeatures(source.skeleton)
    walk_features = np.array([features.compute(w.pose) for w in walks])
    clip_features = np.array([features.compute(source.clip(f.clip).sample(f.time)) for f in frames])
    assert np.min(np.linalg.norm(walk_features[:, None] - clip_features[None], axis=2)) > 1e-2
    steps = np.linalg.norm(np.diff(walk_features, axis=0), axis=1)
    assert np.all(steps > 1e-3)  # poses of their own, not one pose repeated
    assert {w.clip for w in walks} == {"walks"}


def test_the_report_scores_both_families_of_poses_no_clip_holds(evaluation):
    report = evaluation[0]
    assert report["frames"]["dynamic"] == report["frames"]["walks"] == 6
    assert {"dynamic", "walks"} <= set(report["methods"]["artprt"])
    assert report["methods"]["artprt"]["walks"]["error"] != report["methods"]["artprt"]["dynamic"]["error"]


def test_a_frame_with_its_own_pose_bakes_as_its_clip_frame():
    source = load_character(SAMPLE_PATH)
    settings = BakeSettings(rays=16)
    clip_frame = bake(source, [PoseSample("walk", 0.3)], settings, progress=False).transfer
    pose = source.clip("walk").sample(0.3)
    posed = bake(source, [PoseSample("mine", 0.0, pose=pose)], settings, progress=False).transfer
    np.testing.assert_array_equal(clip_frame, posed)


def test_report_is_self_contained_and_every_picture_reads(evaluation):
    report, folder, _, _ = evaluation
    assert json.loads((folder / "report.json").read_text()) == json.loads(json.dumps(report))
    page = (folder / "report.html").read_text()
    assert not re.search(r"""(src|href)=["'](?!data:)""", page)  # nothing outside the file
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == 5
    for data in images:
        picture = iio.imread(base64.b64decode(data))
        assert picture.shape[0] > 200 and picture.std() > 10
    for name in ("paper PCA (8, 22)", "baker noise", "frame ÷ (sample + skin)"):
        assert name in page


def test_cli_writes_the_report_and_prints_the_table(sample_asset, tmp_path):
    asset, cache = sample_asset
    result = artprt("evaluate", SAMPLE_PATH, asset, "--clips", "crouch@80%:100%", "--gt-rays", "32",
                    "--baselines", "mean,unshadowed", "--train-frames", "2", "--speed-frames", "0", "--no-images",
                    "--cache", cache, "-o", tmp_path / "r")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert list(report["methods"]) == ["mean", "unshadowed", "artprt"]
    assert "speed" not in report
    assert "mean transfer" in result.stdout and "artprt (the asset)" in result.stdout


@pytest.mark.parametrize("extra, message", [
    (["--baselines", "mean,bogus"], "--baselines mean,bogus: give all, none or some of"),
    (["--gt-rays", "0"], "--gt-rays must be an integer from 1 to 65536"),
    (["--clips", "nosuch"], "no clip named 'nosuch' (clips: walk, wave, crouch, reach)"),
    ([], "records no held-out clips; give --clips or --dynamic"),
])
def test_cli_bad_input_is_one_line(sample_asset, tmp_path, extra, message):
    asset, cache = sample_asset
    result = artprt("evaluate", SAMPLE_PATH, asset, *extra, "--cache", cache, "-o", tmp_path / "r")
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_glb_the_asset_did_not_come_from_is_refused(sample_asset, tmp_path):
    other = tmp_path / "other.glb"
    other.write_bytes(SAMPLE_PATH.read_bytes() + b"  ")
    with pytest.raises(EvaluationError, match="is not the file sample.prt was exported from"):
        evaluate(other, sample_asset[0], tmp_path / "r", EvaluateOptions(dynamic=2))


def test_an_asset_without_clips_is_scored_without_the_timing(sample_asset, tmp_path):
    from artprt.exporter.export import ExportOptions, export

    _, cache = sample_asset
    train = parse_clip_list("walk,wave,crouch@0%:50%")
    export(SAMPLE_PATH, tmp_path / "bare.prt", ExportOptions(train=train, rays=32, pca=(8, 32), store_clips=False),
           jobs=2, cache=BakeCache(cache), progress=False)
    report = evaluate(SAMPLE_PATH, tmp_path / "bare.prt", tmp_path / "r",
                      EvaluateOptions(dynamic=2, gt_rays=32, train_frames=2, images=False, jobs=2,
                                      cache=BakeCache(cache), progress=False))
    assert "speed" not in report and report["frames"]["dynamic"] == 2
    assert (tmp_path / "r" / "report.html").is_file()


def test_inputs_the_baselines_cannot_use_are_refused(sample_asset, tmp_path):
    from artprt.exporter.asset_content import write_character_asset

    with pytest.raises(EvaluationError, match=r"the training clips give 1 frame\(s\)"):
        evaluate(SAMPLE_PATH, sample_asset[0], tmp_path / "r",
                 EvaluateOptions(train=parse_clip_list("wave@0%:1%"), dynamic=2))
    write_character_asset(load_character(SAMPLE_PATH), tmp_path / "no_model.prt")
    with pytest.raises(EvaluationError, match="has no transfer model"):
        evaluate(SAMPLE_PATH, tmp_path / "no_model.prt", tmp_path / "r", EvaluateOptions(dynamic=2))
    assert not (tmp_path / "r").exists()


def test_capsules_darken_what_they_should_and_cost_what_they_trace(evaluation):
    """Capsules fitted to the skin, posed per frame: each capsule method darkens the lobe
    or static transfer it multiplies toward the truth, and tracing costs more than the
    form factors."""
    methods = evaluation[0]["methods"]

    def error(name, set_name="training"):
        return methods[name][set_name]["error"]

    for set_name in ("training", "held_out"):
        assert error("capsule_traced", set_name) < error("capsule_ao", set_name) < error("unshadowed", set_name)
        assert error("static_ao_capsule_traced", set_name) < error("static_ao", set_name)
    assert methods["capsule_traced"]["cost_ns_per_vertex"] > 3 * methods["capsule_ao"]["cost_ns_per_vertex"] > 0
    assert methods["static_ao_capsule_ao"]["model_bytes"] > methods["static_ao"]["model_bytes"]
