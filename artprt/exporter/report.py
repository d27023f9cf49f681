"""The evaluation report: ``report.json``, its plots and images, and a self-contained
``report.html`` (every picture embedded as a PNG)."""

import base64
import html
import json
import io
from pathlib import Path

import numpy as np

from ..format.atomic import write_atomic
from ..runtime.lighting import Lighting
from .baselines import LABELS, Model
from .evaluate import SETS
from .fit import reduce_vertices, vertex_spectrum
from .frames import pose_of
from .metrics import transfer_error

STORAGE_ROWS = ("linear", "pca_15_500", "pca_8_22", "artprt")
SWEEP_COMPONENTS = (1, 2, 4, 8, 22, 64)  # v′ of the "visual artifacts due to PCA" strip
IMAGE_SIZE = (300, 400)
COLOURS = {"unshadowed": "#999999", "static_ao": "#b8a26b", "dynamic_ao": "#e0a030", "mean": "#6b8fb8",
           "linear": "#5a5a9e", "pca_8_22": "#c0504d", "pca_15_500": "#d98c8a", "capsule_ao": "#8c6bb8",
           "capsule_traced": "#5b3d8c", "artprt": "#2e8b57"}


def write_report(folder, report, run, truths, scores):
    """Plots and images into ``report``'s figures, then ``report.json`` and ``report.html``."""
    figures = {"errors": error_bars(report), "linearity": linearity(report, scores),
               "spectra": spectra(report, run)}
    if run.options.images:
        figures.update(frame_images(run, truths))
    pngs = {}
    for name, figure in figures.items():
        pngs[name] = figure if isinstance(figure, bytes) else _png(figure)
        write_atomic(Path(folder) / f"{name}.png", pngs[name])
    write_atomic(Path(folder) / "report.json", (json.dumps(report, indent=2) + "\n").encode())
    write_atomic(Path(folder) / "report.html", page(report, pngs).encode())


def _figure(*grid, **options):
    """A matplotlib figure and its axes, outside pyplot: no backend or global state touched."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=options.pop("figsize"))
    return figure, figure.subplots(*grid, **options)


def _png(figure):
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    return buffer.getvalue()


def _sets(report):
    return [name for name in SETS
            if any(name in row for row in report["methods"].values())]


def error_bars(report):
    """E of every method on every set, the baker's noise as a dashed line. The axis
    stops a little above the worst method but one (an unshadowed E of 1.4 would flatten
    the rest); a bar that runs past it carries its value at the top."""
    from matplotlib import colormaps

    sets, names = _sets(report), list(report["methods"])
    values = np.array([[report["methods"][n].get(s, {}).get("error", np.nan) for n in names] for s in sets])
    worst = np.sort(np.nanmax(values, axis=0))
    top = 1.15 * (worst[-1] if len(worst) < 2 or worst[-1] <= 1.6 * worst[-2] else 1.3 * worst[-2])
    figure, axes = _figure(figsize=(9, 4))
    width = 0.8 / len(sets)
    for s, set_name in enumerate(sets):
        x = np.arange(len(names)) + (s - (len(sets) - 1) / 2) * width
        bars = axes.bar(x, values[s], width, label=set_name.replace("_", "-"),
                        color=colormaps["viridis"](0.2 + 0.6 * s / max(len(sets) - 1, 1)))
        axes.bar_label(bars, labels=[f"{v:.2f}" if v <= top else "" for v in values[s]], fontsize=7, padding=1)
        for xi, v in zip(x, values[s]):
            if v > top:
                axes.text(xi, 0.97 * top, f"{v:.2f}", ha="center", va="top", fontsize=7, rotation=90, color="white")
    if report["noise"]:
        axes.axhline(report["noise"]["error"], color="k", linestyle="--", linewidth=1,
                     label=f"baker noise at {report['noise']['rays']} rays")
    axes.set_xticks(np.arange(len(names)), [LABELS.get(n, n) for n in names], rotation=25, ha="right")
    axes.set_ylabel("E (relative RMS shading error)")
    axes.set_title(f"{report['character']}: error against {report['ground_truth_rays']}-ray ground truth")
    axes.legend(fontsize=8)
    axes.set_ylim(0, top)
    return figure


def linearity(report, scores):
    """The paper's empirical proof of linearity: E per frame on training, held-out and
    dynamic frames side by side, and the distribution of per-vertex errors."""
    shown = [n for n in ("mean", "linear", "pca_8_22", "artprt") if n in report["methods"]]
    figure, (frames_axes, vertex_axes) = _figure(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    start = 0
    for set_name in _sets(report):
        count = report["frames"][set_name]
        for name in shown:
            frame_errors = report["methods"][name][set_name]["frame_errors"]
            frames_axes.plot(np.arange(start, start + count), frame_errors, color=COLOURS.get(name), linewidth=1,
                             label=LABELS[name] if start == 0 else None)
        frames_axes.axvline(start - 0.5, color="k", linewidth=0.5)
        frames_axes.text(start + count / 2, 1.0, set_name.replace("_", "-"), ha="center", va="bottom",
                         transform=frames_axes.get_xaxis_transform(), fontsize=9)
        start += count
    frames_axes.set_xlabel("frame")
    frames_axes.set_ylabel("E of the frame")
    frames_axes.set_ylim(bottom=0)
    frames_axes.legend(fontsize=8)
    held = "held_out" if "held_out" in scores else _sets(report)[-1]
    bins = np.logspace(-3, 1, 60)
    for name in shown:
        vertex_axes.hist(np.clip(scores[held].vertex_errors(name), bins[0], bins[-1]), bins=bins, histtype="step",
                         color=COLOURS.get(name), label=LABELS[name])
    vertex_axes.set_xscale("log")
    vertex_axes.set_xlabel(f"per-vertex E, {held.replace('_', '-')} frames")
    vertex_axes.set_ylabel("vertices")
    vertex_axes.legend(fontsize=8)
    return figure


def spectra(report, run):
    """PCA drop-off over pose features and over vertices, with the paper's and the
    asset's sizes marked."""
    figure, (pose_axes, vertex_axes) = _figure(1, 2, figsize=(11, 3.6))
    variances = np.asarray(report["pose_variances"])
    pose_axes.semilogy(np.arange(1, len(variances) + 1), 1 - np.cumsum(variances) / variances.sum() + 1e-12)
    sigma = vertex_spectrum(run.fits(8))[1]
    energy = sigma ** 2
    vertex_axes.semilogy(np.arange(1, len(energy) + 1), 1 - np.cumsum(energy) / energy.sum() + 1e-12,
                         label="a′ = 8")
    for name in ("pca_8_22", "pca_15_500", "artprt"):
        row = report["methods"].get(name, {})
        components = row.get("components")
        if components:
            pose_axes.axvline(components[0], color=COLOURS[name], linestyle=":", label=LABELS[name])
            if components[1] and components[1] <= len(energy) and not row.get("blocks"):  # one basis only
                vertex_axes.axvline(components[1], color=COLOURS[name], linestyle=":", label=LABELS[name])
    pose_axes.set(xlabel="pose components a′", ylabel="variance left out", xscale="log",
                  title="PCA over pose features")
    vertex_axes.set(xlabel="vertex components v′", ylabel="model energy left out", xscale="log",
                    title="PCA over vertices (weighted, of the fitted model)")
    pose_axes.legend(fontsize=8)
    vertex_axes.legend(fontsize=8)
    return figure


def frame_images(run, truths):
    """A held-out frame (else a training one) under the sky preset: the methods over
    their error maps, and the strip of increasing v′."""
    from ..preview.camera import Camera
    from ..preview.pictures import ERROR_SCALE_LABEL, Panels, colour_bar, exposure_for, label_grid, png_bytes
    from ..runtime.render import Renderer
    from .textures import base_color_images

    set_name = "held_out" if truths["held_out"] is not None else "training"
    index = len(run.sample_sets[set_name]) // 2
    frame = run.sample_sets[set_name][index]
    truth = truths[set_name][index]
    character = run.runtime
    shaded = character.new_instances()
    pose_of(run.character, frame, shaded.poses[0])
    character.evaluate(shaded, Lighting.preset("sky", order=run.order))
    sample = run.set_samples(set_name)[index]

    def radiance(transfer):
        return character.albedo_over_pi * (transfer @ shaded.character_lights[0])

    renderer = Renderer(character, IMAGE_SIZE, textures=base_color_images(run.source))
    try:
        view = Camera.around(shaded.positions, IMAGE_SIZE).view_projection(0.0)
        renderer.set_palette(shaded.palette)
        panels = Panels(renderer, view, radiance(truth), exposure_for(radiance(truth)))

        def render(transfer):
            return panels.shaded(radiance(transfer))

        def error_map(transfer):
            return panels.error_map(radiance(transfer))

        shown = [n for n in ("artprt", "pca_8_22", "unshadowed") if n in run.methods]
        estimates = {n: run.methods[n].transfer(sample) for n in shown}
        top = [render(truth)] + [render(estimates[n]) for n in shown]
        bottom = [colour_bar(top[0].shape)] + [error_map(estimates[n]) for n in shown]
        labels = [["ground truth"] + [LABELS[n] for n in shown],
                  [ERROR_SCALE_LABEL] + [f"E {transfer_error(estimates[n], truth):.3f}" for n in shown]]
        grid = label_grid([top, bottom], labels)
        fit = run.fits(8)
        spectrum = vertex_spectrum(fit)
        sweep = [k for k in SWEEP_COMPONENTS if k <= len(spectrum[1])]
        models = [Model(reduce_vertices(fit, k, spectrum=spectrum, clamped=False).runtime_model()).transfer(sample)
                  for k in sweep]
        strip = label_grid([[render(m) for m in models] + [render(truth)],
                            [error_map(m) for m in models] + [colour_bar(top[0].shape)]],
                           [[f"a' 8, v' {k}" for k in sweep] + ["ground truth"],
                            [f"E {transfer_error(m, truth):.3f}" for m in models] + [ERROR_SCALE_LABEL]])
    finally:
        renderer.release()
    return {"frame": png_bytes(grid), "vertex_components": png_bytes(strip)}


def page(report, pngs):
    """The self-contained HTML page of a report."""
    def image(name, alt):
        if name not in pngs:
            return ""
        data = base64.b64encode(pngs[name]).decode()
        return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'

    e = html.escape
    sections = [f"<h1>artprt evaluation: {e(report['character'])}</h1>",
                f"<p>{e(Path(report['asset']).name)} ({report['asset_bytes']:,} bytes) against "
                f"{report['ground_truth_rays']}-ray ground truth; {report['vertices']:,} vertices, SH order "
                f"{report['sh_order']}; frames scored: {_frame_counts(report)}. E is EVALUATION.md's relative RMS "
                f"shading error under random ordinary lighting.{_caveats(report)}</p>",
                "<h2>Errors</h2>", error_table(report), image("errors", "error per method"),
                "<h2>Storage (the seed paper's table)</h2>", storage_table(report),
                "<h2>Training against held-out: linearity</h2>", image("linearity", "errors per frame"),
                "<h2>PCA drop-off</h2>", image("spectra", "PCA spectra"),
                f"<h2>One {'held-out' if report['frames']['held_out'] else 'training'} frame</h2>",
                image("frame", "frame images"),
                "<h2>Visual artifacts due to PCA: increasing v′</h2>", image("vertex_components", "v′ strip")]
    if "speed" in report:
        sections += ["<h2>Speed</h2>", speed_table(report)]
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;"
             "text-align:right}th:first-child,td:first-child{text-align:left}img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>artprt evaluation: "
            f"{e(report['character'])}</title><style>{style}</style></head><body>{''.join(sections)}</body></html>")


def _caveats(report):
    notes = []
    if report["ground_truth_rays"] < 1024:
        notes.append(" The ground truth has fewer than the 1024 rays EVALUATION.md asks for: a quick look, "
                     "not a result.")
    if report["asset_augmented_poses"]:
        notes.append(f" The asset also trained on {report['asset_augmented_poses']} dynamic poses of its own "
                     f"seed; the dynamic set here (seed {report['seed']}) is made the same way, the walks are "
                     "a family it never saw.")
    return "".join(notes)


def _frame_counts(report):
    return ", ".join(f"{count} {name.replace('_', '-')}" for name, count in report["frames"].items() if count)


def _table(header, rows):
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def error_table(report):
    sets = _sets(report)
    key = "held_out" if "held_out" in sets else sets[-1]
    header = ["method"] + [f"E {s.replace('_', '-')}" for s in sets] + [
        f"vertex E median / p90 / p99 ({key.replace('_', '-')})", "cost per vertex (ns)", "model bytes",
        "% of training data", "% of one mesh's transfer"]
    rows = []
    for row in report["methods"].values():
        sizes = [f"{row['model_bytes']:,}", f"{row['percent_of_training_data']:.3f}",
                 f"{row['percent_of_mesh_transfer']:.1f}"]
        rows.append([row["label"]] + [f"{row[s]['error']:.3f}" for s in sets] + [
            f"{row[key]['vertex_error_median']:.3f} / {row[key]['vertex_error_p90']:.3f} / "
            f"{row[key]['vertex_error_p99']:.3f}", f"{row['cost_ns_per_vertex']:,.0f}"] + sizes)
    if report["noise"]:
        rows.append([f"baker noise ({report['noise']['rays']} rays)", f"{report['noise']['error']:.3f}"]
                    + [""] * (len(header) - 2))
    return _table(header, rows)


def storage_table(report):
    rows = []
    for name in STORAGE_ROWS:
        row = report["methods"].get(name)
        if row:
            a, v = row["components"]
            held = row.get("held_out", {}).get("error")
            blocks = row.get("blocks")
            where = " in joint frames" if blocks and blocks.get("joint_frames") else ""
            components = (f"a′ {a}; {blocks['block_count']} vertex blocks of {blocks['block_size']}{where}, each R "
                          f"{blocks['block_pose_components']}, K {v}" if blocks else f"a′ {a}, v′ {v if v else 'all'}")
            rows.append([row["label"], components, f"{row['model_bytes']:,}",
                         f"{row['percent_of_training_data']:.3f}", f"{row['percent_of_mesh_transfer']:.1f}",
                         "—" if held is None else f"{held:.3f}"])
    return _table(["model", "components", "bytes", "% of training data", "% of one mesh's transfer",
                   "E held-out"], rows)


def speed_table(report):
    s = report["speed"]
    return _table(["frame median (ms)", "frame p99 (ms)", "sample + skin median (ms)", "frame ÷ (sample + skin)",
                   "frame ÷ skin alone", "frames", "clip"],
                  [[f"{s['frame_ms_median']:.3f}", f"{s['frame_ms_p99']:.3f}", f"{s['skinning_ms_median']:.3f}",
                    f"{s['ratio']:.2f}", f"{s['ratio_to_skin_only']:.2f}", s["frames"], s["clip"]]])
