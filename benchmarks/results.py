"""docs/RESULTS.md and its images, from ``artprt evaluate`` on every test character.

    python benchmarks/results.py [CHARACTER ...] [--cache DIR] [--dynamic 40] [--jobs 2] [--replace] [--reuse]

Exports each character's default asset on its standard split (ATTRIBUTION.md; the
sample character trains on walk, wave and the first half of crouch), evaluates it with
``--dynamic`` poses into out/results/NAME/ (report.html, report.json), copies the main
images into docs/images/results/, and writes docs/RESULTS.md from the reports, adding
benchmarks/results/size_accuracy.json and runtime.json where they exist. Every sentence
that compares artprt with another method is computed from the reports. ``--replace``
rewrites only the named characters' sections of the existing RESULTS.md (say, the sample
character after it changes), each marked with the commit it came from, and keeps the rest;
``--reuse`` writes from the reports of the last run instead of running.
"""

import argparse
import json
import math
import shutil
from pathlib import Path

from common import ROOT, SHARED, STANDARD_SPLITS, context, default_export

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.baselines import CAPSULE_BASELINES, TRACED_DIRECTIONS
from artprt.exporter.evaluate import EvaluateOptions, evaluate
from artprt.format.atomic import write_atomic
from artprt.samples.demo import TRAIN, VALIDATE
from artprt.samples.sample_character import SAMPLE_PATH

CHARACTERS = {"Fox": SHARED / "Fox.glb", "RobotExpressive": SHARED / "RobotExpressive.glb",
              "BrainStem": SHARED / "BrainStem.glb", "sample": SAMPLE_PATH}
SPLITS = {**{Path(name).stem: split for name, split in STANDARD_SPLITS.items()}, "sample": (TRAIN, VALIDATE)}
# An independent implementation's held-out E on RobotExpressive's standard split (issue 7)
INDEPENDENT = {"unshadowed": 1.08, "mean": 0.30, "dynamic_ao": 0.20, "linear": 0.09, "pca_8_22": 0.20}
IMAGES = ("errors", "frame", "linearity")
CAPSULE_SECTION = "The capsule baselines"
CAPSULE_TEXT = (
    "They need no training: a capsule per joint fitted to the skin it carries most (`exporter/capsules.py`: the "
    "vertices whose heaviest weight is the joint's, their principal axis, the median distance from it as the "
    "radius, the segment between their extremes less a radius), posed rigidly with its joint; a vertex ignores "
    "the capsules of the joints it is skinned to and any it lies inside (`runtime/capsules.py`), so what shadows "
    "it from within its own bones is left to the static transfer. **Capsule AO** is what engines ship: each "
    "capsule as the sphere at its point nearest the vertex, its exact cosine-weighted form factor (horizon "
    "included), the visibilities multiplied. **Capsule SH visibility** is the closed form that SH "
    "exponentiation over sphere sets (Ren et al. 2006) approximates without its log space "
    "(`runtime.capsules.occluded_sh`): each capsule as up to three spheres along it, each sphere's exact "
    "cosine-weighted share and the exact SH of the clamped cosine over its horizon-clipped cap, the union "
    "halfway between the product rule and the largest share; no directions are traced. **Capsule visibility, "
    "traced** tests "
    f"{TRACED_DIRECTIONS} directions over the sphere exactly against the capsules and projects what they hide: "
    "the ceiling of any capsule or sphere-set method (SH exponentiation, Ren et al. 2006, approximates it). "
    "Each alone and multiplied onto static AO or the mean transfer (direction by direction for the traced one), "
    "as engines combine them with baked AO; each base's one parameter, a scale of the radii, is chosen on 16 "
    "training frames by its capsule AO. Cost per vertex: the median time one method takes to give a frame's "
    "transfer, over the vertices, on 8 held-out frames (numpy, this machine at its load of the moment: compare "
    "rows of one table only); for artprt that is the analysis path (`Character.transfer`: the whole transfer, "
    "turned into the character frame), not its shading path, which folds the light into the model first (the "
    "runtime line of each section).")
DOCS = ROOT / "docs"


def run(name, folder, cache, dynamic, jobs):
    """Export and evaluate one character; returns its report."""
    asset = folder / f"{name}.prt"
    default_export(CHARACTERS[name], *SPLITS[name], asset, cache, jobs)
    options = EvaluateOptions(dynamic=dynamic, jobs=jobs, cache=cache)
    report = evaluate(CHARACTERS[name], asset, folder / name, options)
    images = DOCS / "images" / "results"
    images.mkdir(parents=True, exist_ok=True)
    for image in IMAGES:
        shutil.copyfile(folder / name / f"{image}.png", images / f"{name}_{image}.png")
    return report


def error_of(row, set_name):
    return row[set_name]["error"] if set_name in row else float("nan")


def error_table(report):
    lines = ["| method | E held-out | E training | E dynamic | E walks | vertex E held-out (median / p90 / p99) "
             "| cost per vertex (ns) | model bytes | % of training data | % of one mesh's transfer |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in report["methods"].values():
        held = row["held_out"]
        sizes = (f"{row['model_bytes']:,}", f"{row['percent_of_training_data']:.3f}",
                 f"{row['percent_of_mesh_transfer']:.0f}")
        errors = " | ".join(f"{error_of(row, s):.3f}" if s in row else "—"
                            for s in ("held_out", "training", "dynamic", "walks"))
        cost = f"{row['cost_ns_per_vertex']:,.0f}" if "cost_ns_per_vertex" in row else "—"
        lines.append(f"| {row['label']} | {errors} "
                     f"| {held['vertex_error_median']:.3f} / {held['vertex_error_p90']:.3f} / "
                     f"{held['vertex_error_p99']:.3f} | {cost} | " + " | ".join(sizes) + " |")
    noise = report["noise"]
    lines.append(f"| *baker noise, {noise['rays']} against {report['ground_truth_rays']} rays* | | {noise['error']:.3f} "
                 "| | | | | | | |")
    return "\n".join(lines)


def issue_21_bound(methods, set_name, what):
    """Issue 21's bound on one set: artprt at or below every baseline but the full linear
    model, whatever its size, and (held out) within 5 % of that one."""
    mine = error_of(methods["artprt"], set_name)
    if math.isnan(mine):  # the set was not scored
        return []
    others = {name: error_of(row, set_name) for name, row in methods.items() if name not in ("artprt", "linear")}
    best = min(others, key=others.get)
    verdict = "at or below" if mine <= others[best] else "**above**"
    lines = [f"- {what}: artprt's E is {verdict} every baseline's but the full linear model's (the best of them: "
             f"{methods[best]['label']}, {others[best]:.5f}; artprt {mine:.5f}; issue 21)."]
    if set_name == "held_out":
        ratio = mine / error_of(methods["linear"], set_name)
        lines.append(f"- Held-out clips: artprt's E is {ratio:.3f}× the full linear model's "
                     f"({'within' if ratio <= 1.05 else '**beyond**'} the 5 % issue 21 allows).")
    return lines


def capsule_bound(methods, set_name, what):
    """Issue 29's bound on one set: artprt at most 0.85× the best capsule baseline, alone
    or on a static transfer."""
    mine = error_of(methods["artprt"], set_name)
    capsules = {name: error_of(methods[name], set_name) for name in CAPSULE_BASELINES if name in methods}
    if math.isnan(mine) or not capsules:
        return []
    best = min(capsules, key=capsules.get)
    ratio = mine / capsules[best]
    return [f"- {what}: artprt's E is {ratio:.3f}× the best capsule baseline's ({methods[best]['label']}, "
            f"{capsules[best]:.4f}; artprt {mine:.4f}; issue 29 asks at most 0.85×: "
            f"{'met' if ratio <= 0.85 else '**not met**'})."]


def verdicts(report):
    """What artprt beats and what it does not, in sentences computed from the report."""
    m, out = report["methods"], []
    a = m["artprt"]

    def compare(name, set_name, what):
        mine, theirs = error_of(a, set_name), error_of(m[name], set_name)
        verb = "beats" if mine < theirs else "does **not** beat"
        size = ""
        if "model_bytes" in m[name]:
            size = f", at {a['model_bytes'] / m[name]['model_bytes']:.2g}× its model bytes"
        digits = 3 if f"{mine:.3f}" != f"{theirs:.3f}" else 5  # a near tie shows the digits that decide it
        out.append(f"- {what}: artprt {verb} {m[name]['label']} ({mine:.{digits}f} against {theirs:.{digits}f}){size}.")

    compare("pca_8_22", "held_out", "Held-out clips")
    compare("linear", "held_out", "Held-out clips")
    compare("dynamic_ao", "held_out", "Held-out clips")
    if "dynamic" in a:
        compare("linear", "dynamic", "Dynamic poses")
        compare("mean", "dynamic", "Dynamic poses")
        compare("dynamic_ao", "dynamic", "Dynamic poses")
        below = round(100 * (1 - error_of(a, "dynamic") / error_of(m["linear"], "dynamic")))
        where = f"{below} % below" if below >= 0 else f"{-below} % above"
        out.append(f"- Dynamic poses: artprt's E is {where} the full linear model's "
                   f"({'meets' if below >= 30 else 'short of'} issue 8's 30 % below).")
    if "walks" in a:  # a family no export trains on (issue 21)
        for name in ("linear", "mean", "dynamic_ao"):
            compare(name, "walks", "Walks (poses of a family it never trained on)")
        below = round(100 * (1 - error_of(a, "walks") / error_of(m["linear"], "walks")))
        where = f"{below} % below" if below >= 0 else f"{-below} % above"
        out.append(f"- Walks: artprt's E is {where} the full linear model's "
                   f"({'meets' if below >= 30 else 'short of'} issue 21's 30 % below).")
    for set_name, what in (("held_out", "Held-out clips"), ("dynamic", "Dynamic poses"), ("walks", "Walks")):
        out.extend(issue_21_bound(m, set_name, what))
    for set_name, what in (("held_out", "Held-out clips"), ("training", "Training frames"),
                           ("dynamic", "Dynamic poses"), ("walks", "Walks")):
        out.extend(capsule_bound(m, set_name, what))
    out.append(f"- Size: the default asset holds {a['model_bytes']:,} model bytes, "
               f"{a['model_bytes'] / report['mesh_transfer_bytes']:.2f}× one mesh's raw transfer "
               f"({report['mesh_transfer_bytes']:,} bytes); the best model within that is in the size–accuracy section.")
    if "speed" in report:
        s = report["speed"]
        out.append(f"- Runtime: a frame takes {s['frame_ms_median']:.2f} ms (median) against {s['skinning_ms_median']:.2f} ms "
                   f"for sampling and skinning alone: ratio {s['ratio']:.2f} "
                   f"({'within' if s['ratio'] <= 1.3 else 'above'} the 1.3 the runtime issue asks).")
    return "\n".join(out)


def storage_table(report):
    lines = ["| model | a′, v′ (or blocks) | model bytes | % of training data | % of one mesh's transfer | E held-out |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in ("linear", "pca_15_500", "pca_8_22", "artprt"):
        row = report["methods"][name]
        a, v = row["components"]
        blocks = row.get("blocks")
        where = " in joint frames" if blocks and blocks.get("joint_frames") else ""
        sizes = (f"{a}; {blocks['block_count']} blocks of {blocks['block_size']}{where}, "
                 f"R {blocks['block_pose_components']}, K {v}" if blocks else f"{a}, {v or 'all'}")
        lines.append(f"| {row['label']} | {sizes} | {row['model_bytes']:,} | {row['percent_of_training_data']:.3f} "
                     f"| {row['percent_of_mesh_transfer']:.0f} | {error_of(row, 'held_out'):.3f} |")
    return "\n".join(lines)


def independent_table(report):
    lines = ["| method | independent implementation | artprt evaluate | difference |", "| --- | --- | --- | --- |"]
    for name, theirs in INDEPENDENT.items():
        ours = error_of(report["methods"][name], "held_out")
        lines.append(f"| {report['methods'][name]['label']} | ≈ {theirs:.2f} | {ours:.3f} | {100 * (ours / theirs - 1):+.0f} % |")
    return "\n".join(lines)


def size_accuracy_section():
    path = ROOT / "benchmarks" / "results" / "size_accuracy.json"
    if not path.exists():
        return ""
    shutil.copyfile(path.with_suffix(".png"), DOCS / "images" / "results" / "size_accuracy.png")
    lines = ["## Size against accuracy", "",
             "`python benchmarks/size_accuracy.py` sweeps the paper's reduction over a′ × v′ × quantization and scores "
             "every model on the same held-out frames (grey points; the blue line is their lower envelope). "
             "The green points are vertex blocks in joint frames, artprt's default layout (`exporter/blocks.py`, "
             "FORMAT.md §3.6: per-block pose directions and bases, each block's transfer in the frame of its joint), "
             "trained as the default is (the clips and one dynamic pose per clip frame), over a′ × block size × R × K, "
             "int8, and the green line their envelope. The orange line is the envelope of vertex blocks in the "
             "character frame (§3.5, trained on the clips), the layout before. The dotted line is one mesh's raw "
             "transfer.", "",
             "![size–accuracy](images/results/size_accuracy.png)", "",
             "| character | held-out frames | paper PCA (8, 22) | best paper reduction within one mesh's transfer "
             "| best character-frame blocks within it | best joint-frame blocks within it | artprt default |",
             "| --- | --- | --- | --- | --- | --- | --- |"]

    def best_within(envelope, limit):
        within = [p for p in envelope if p["model_bytes"] <= limit]
        return min(within, key=lambda p: p["held_out_error"]) if within else None

    for result in json.loads(path.read_text()):
        limit = result["mesh_transfer_bytes"]
        paper = best_within(result["paper_envelope"], limit)
        paper_text = (f"E {paper['held_out_error']:.3f} at {paper['model_bytes']:,} B (a′ {paper['pose_components']}, "
                      f"v′ {paper['vertex_components']}, {paper['encoding']})" if paper else "none")
        block_texts = [block_text(best_within(result[key], limit)) for key in ("blocks_envelope", "joint_blocks_envelope")]
        pca, mine = result["paper"]["pca_8_22"], result["artprt"]
        lines.append(f"| {result['character']} | {result['held_out_frames']} | E {pca['held_out_error']:.3f} at "
                     f"{pca['model_bytes']:,} B | {paper_text} | {' | '.join(block_texts)} | "
                     f"E {mine['held_out_error']:.3f} at {mine['model_bytes']:,} B |")
    return "\n".join(lines) + "\n"


def block_text(point):
    if point is None:
        return "none"
    return (f"E {point['held_out_error']:.3f} at {point['model_bytes']:,} B (a′ {point['pose_components']}, blocks of "
            f"{point['block_size']}, R {point['block_pose_components']}, K {point['vertex_components']}, "
            f"{point['encoding']})")


def document(reports, run_context):
    first = next(iter(reports.values()))
    parts = ["# Results", "",
             f"Generated by `python benchmarks/results.py` (commit {run_context['commit']}, {run_context['machine']}); "
             "do not edit by hand. Every figure follows `../shared/design/EVALUATION.md`: E is the relative RMS "
             f"shading error under random ordinary lighting, against {first['ground_truth_rays']}-ray ground truth, "
             f"on training frames ({first['frames']['training']}, evenly spread), held-out clips and "
             f"{first['frames']['dynamic']} seeded dynamic poses of each of two families: `dynamic` (blends of two "
             "training clips, and training poses whose joints each move on their own: the family the default also "
             "trains on, another seed) and `walks` (every joint on its own random walk within its observed range: "
             "a family no export trains on). artprt is the default export (no model options: the best "
             f"estimated E within a 1 MB model, trained on the clips and on as many dynamic poses of its own seed) at "
             f"{first['training_rays']} training rays; the baselines learn from the clips alone.", "",
             f"## {CAPSULE_SECTION}", "", CAPSULE_TEXT, ""]
    robot = reports.get("RobotExpressive")
    if robot:
        parts += ["## RobotExpressive against an independent implementation", "", independent_table(robot), ""]
    for name, report in reports.items():
        parts += [f"## {name}", "",
                  f"{report['vertices']:,} vertices, {report['training_frames']} training frames; scored "
                  f"{report['frames']['training']} training, {report['frames']['held_out']} held-out, "
                  f"{report['frames']['dynamic']} dynamic frames (the family the default trains on too, another "
                  f"seed) and {report['frames'].get('walks', 0)} walks (every joint on its own random walk within "
                  "its observed range: a family no export trains on). "
                  f"Full report: `out/results/{name}/report.html`.", "",
                  error_table(report), "", "The seed paper's storage table:", "", storage_table(report), "",
                  "Where artprt stands:", "", verdicts(report), "",
                  f"![errors](images/results/{name}_errors.png)", "",
                  f"![a held-out frame](images/results/{name}_frame.png)", "",
                  f"![training against held-out](images/results/{name}_linearity.png)", ""]
    parts.append(size_accuracy_section())
    return "\n".join(parts)


def replace_sections(old, new, names, run_context):
    """``old`` (a RESULTS.md) with the ``## NAME`` section of each of ``names`` taken
    from ``new``, marked with the commit that regenerated it."""
    def sections(text):
        head, *parts = text.split("\n## ")
        return head, {part.split("\n", 1)[0]: part for part in parts}

    head, kept = sections(old)
    _, fresh = sections(new)
    if CAPSULE_SECTION in fresh:  # the protocol of the sections regenerated, first after the head
        kept = {CAPSULE_SECTION: fresh[CAPSULE_SECTION], **{k: v for k, v in kept.items() if k != CAPSULE_SECTION}}
    for name in names:
        title, body = fresh[name].split("\n", 1)
        kept[name] = (f"{title}\n\nRegenerated alone by `python benchmarks/results.py {name} --replace` "
                      f"(commit {run_context['commit']}, {run_context['machine']}).\n{body}")
    return "\n## ".join([head, *kept.values()])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("characters", nargs="*", default=list(CHARACTERS))
    parser.add_argument("--cache", type=Path, help="bake cache (default: the user's)")
    parser.add_argument("--dynamic", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--replace", action="store_true",
                        help="rewrite only these characters' sections of the existing RESULTS.md")
    parser.add_argument("--reuse", action="store_true",
                        help="write from the reports of the last run (out/results/NAME/report.json), running nothing")
    args = parser.parse_args()
    cache = BakeCache(args.cache or default_cache_folder())
    folder = ROOT / "out" / "results"
    folder.mkdir(parents=True, exist_ok=True)
    reports = {name: json.loads((folder / name / "report.json").read_text()) if args.reuse
               else run(name, folder, cache, args.dynamic, args.jobs) for name in args.characters}
    text = document(reports, context())
    if args.replace:
        text = replace_sections((DOCS / "RESULTS.md").read_text(), text, list(reports), context())
    write_atomic(DOCS / "RESULTS.md", text.encode())
    print(f"wrote {DOCS / 'RESULTS.md'}")


if __name__ == "__main__":
    main()
