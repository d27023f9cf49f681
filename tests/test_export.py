"""``artprt export`` end to end: the asset validates, and the runtime reproduces the fit."""

import json

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache
from artprt.exporter.export import AUGMENT_SEED, ExportOptions, augmented_poses, export
from artprt.exporter.frames import dynamic_samples, pose_of, parse_clip_list, select_samples
from artprt.exporter.metrics import transfer_error
from artprt.format import validate_asset
from artprt.runtime.character import Character
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import shared_asset
from helpers import artprt


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    options = ExportOptions(train=parse_clip_list("walk,crouch@0%:50%"), rays=32, pca=(6, 24), augment=8)
    report = export(SAMPLE_PATH, folder / "sample.prt", options, jobs=2, cache=BakeCache(folder / "cache"),
                    progress=False)
    return folder, options, report


def test_the_asset_validates_and_records_what_was_chosen(exported):
    folder, _, report = exported
    assert validate_asset(folder / "sample.prt") == []
    character = Character.load(folder / "sample.prt")
    fit = character.metadata["fit"]
    assert (fit["pose_components"], fit["vertex_components"]) == (6, 24) == (
        report["pose_components"], report["vertex_components"])
    assert character.metadata["pose_features"]["kind"] == "matrix"
    assert character.metadata["training_clips"] == ["walk", "crouch@0%:50%"]
    assert set(character.clips) == {"walk", "wave", "crouch", "reach"}  # every clip, trained on or not
    assert report["model_bytes"] < report["total_bytes"]
    stages = report["stage_seconds"]
    assert {"import", "bake", "sums", "ridge fits", "build and quantize", "write"} <= set(stages)
    assert all(seconds >= 0 for seconds in stages.values()) and sum(stages.values()) <= report["seconds"] + 0.01


def test_the_runtime_reproduces_the_fit_on_training_poses(exported):
    folder, options, report = exported
    character = Character.load(folder / "sample.prt")
    source = load_character(SAMPLE_PATH)
    frames = select_samples(source, options.train)
    frames += dynamic_samples(source, frames, character.metadata["bake"]["augment"], AUGMENT_SEED)
    baked = bake(source, frames, BakeSettings(order=4, rays=32), cache=BakeCache(folder / "cache"),
                 progress=False).transfer
    pose = character.rest_pose()
    transfer = np.array([character.transfer(pose_of(source, f, pose)) for f in frames])
    assert transfer.shape == baked.shape and transfer.dtype == np.float32
    # the export keeps no frame: its training error is measured on their sketches, to a few percent
    assert transfer_error(transfer, baked) == pytest.approx(report["training_error"], rel=0.03)
    out = np.empty_like(transfer[0])
    assert character.transfer(character.rest_pose(), out=out) is out


def test_the_cli_exports_the_full_model_without_clips_and_writes_the_report(tmp_path):
    out, report = tmp_path / "full.prt", tmp_path / "report.json"
    result = artprt("export", SAMPLE_PATH, "-o", out, "--train", "walk", "--validate", "wave@0:0.3",
                    "--rays", "16", "--validate-rays", "32", "--pca", "none", "--lambda", "0.1", "--no-clips",
                    "--cache", tmp_path / "cache", "--report", report)
    assert result.returncode == 0, result.stderr
    assert "E held-out (9 frames, 32 rays)" in result.stdout and "λ (ridge)" in result.stdout
    written = json.loads(report.read_text())
    assert written["ridge"] == 0.1 and written["vertex_components"] == load_character(SAMPLE_PATH).mesh.vertex_count
    assert artprt("validate", out).returncode == 0
    character = Character.load(out)
    assert character.clips == {} and character.model.vertex_basis is None


def test_export_errors_are_one_line(tmp_path):
    cases = [(("--pca", "8"), "write A,V"), (("--lambda", "much"), "give auto or a number"),
             (("--budget-mb", "0.0001"), "no reduction fits"), (("--train", "run"), "no clip named 'run'"),
             (("--rays", "0"), "--rays must be"), (("--validate-rays", "0"), "--validate-rays must be"),
             (("--budget-mb", "-1"), "--budget-mb must be a number above 0")]
    for extra, message in cases:
        result = artprt("export", SAMPLE_PATH, "-o", tmp_path / "x.prt", "--rays", "8", "--train", "walk@0:0.2",
                        *extra, "--cache", tmp_path / "cache")
        assert result.returncode == 2, (extra, result.stderr)
        errors = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("bake:")]
        assert len(errors) == 1 and message in errors[0] and "Traceback" not in result.stderr, result.stderr
    assert not (tmp_path / "x.prt").exists()


def test_fox_exports_within_the_budget(tmp_path):
    options = ExportOptions(train=parse_clip_list("Survey,Walk"), validate=parse_clip_list("Run"), rays=64,
                            validate_rays=256, budget_mb=1.0)
    report = export(shared_asset("Fox.glb"), tmp_path / "fox.prt", options, jobs=2,
                    cache=BakeCache(tmp_path / "cache"), progress=False)
    assert validate_asset(tmp_path / "fox.prt") == []
    assert report["model_bytes"] <= 1e6
    assert report["cross_validation_error"] < report["mean_transfer_cv_error"] / 1.5
    # Run is an extrapolation from Survey and Walk: the model is about as good as the mean there
    assert report["validation_error"] < 1.1 * report["mean_transfer_validation_error"]


def test_augmented_training_adds_dynamic_poses_that_evaluate_does_not_draw(sample_asset, tmp_path):
    from artprt.exporter.evaluate import EvaluateOptions, EvaluationError, evaluate
    from artprt.exporter.export import AUGMENT_SEED
    from artprt.exporter.frames import dynamic_samples

    _, cache = sample_asset
    train = parse_clip_list("walk,wave,crouch@0%:50%")
    options = ExportOptions(train=train, rays=32, pca=(8, 32), augment=6)
    report = export(SAMPLE_PATH, tmp_path / "aug.prt", options, jobs=2, cache=BakeCache(cache), progress=False)
    source = load_character(SAMPLE_PATH)
    clip_frames = select_samples(source, train)
    assert report["training_frames"] == len(clip_frames) + 6
    bake_doc = Character.load(tmp_path / "aug.prt").metadata["bake"]
    assert (bake_doc["augment"], bake_doc["augment_seed"]) == (6, AUGMENT_SEED)
    trained = np.array([f.pose.rotation for f in dynamic_samples(source, clip_frames, 6, AUGMENT_SEED)])
    scored = np.array([f.pose.rotation for f in dynamic_samples(source, clip_frames, 6, EvaluateOptions().seed)])
    assert not np.allclose(trained, scored)
    with pytest.raises(EvaluationError, match=f"trained on the dynamic poses of seed {AUGMENT_SEED}"):
        evaluate(SAMPLE_PATH, tmp_path / "aug.prt", tmp_path / "r", EvaluateOptions(dynamic=2, seed=AUGMENT_SEED))


def test_the_default_trains_on_one_dynamic_pose_per_clip_frame():
    assert augmented_poses(ExportOptions(), 441) == 441
    assert augmented_poses(ExportOptions(augment=0), 441) == 0 and augmented_poses(ExportOptions(augment=7), 3) == 7
    assert ExportOptions().joint_frames and not ExportOptions(pca=(8, 22)).joint_frames
    assert not ExportOptions(layout="blocks").joint_frames
