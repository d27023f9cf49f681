"""The ``artprt`` command: thin sub-commands over public functions.

Bad input ends with one line on stderr naming the file and what is wrong, and exit
code 2; no traceback reaches the user. Text that comes from files (names, paths) is
printed escaped, so it cannot forge a line. SIGTERM is handled as Ctrl-C is: writers
remove their temporary files and nothing is left half-written.
"""

import argparse
import json
import math
import os
import signal
import sys
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path

from . import __version__
from .format.errors import ArtprtError

BAD_INPUT = 2
INVALID = 1
INTERRUPTED = 130
TERMINATED = 128 + signal.SIGTERM
GLTF_SUFFIXES = (".glb", ".gltf")
# the extra that installs each third-party module a command may need (pyproject.toml)
EXTRAS = {"scipy": "export", "trimesh": "export", "pygltflib": "export", "embreex": "export", "tqdm": "export",
          "PIL": "export", "DracoPy": "export", "skimage": "export", "moderngl": "gpu", "OpenEXR": "lights",
          "imagecodecs": "lights", "matplotlib": "preview", "imageio": "preview", "imageio_ffmpeg": "preview",
          "distributed": "cluster", "pyglet": "viewer", "meshoptimizer": "meshopt"}
FLAGS = {"held_out": "--clips", "frames": "--max-frames", "ridge": "--lambda", "store_clips": "--no-clips"}


class UsageError(ArtprtError):
    """An input problem the CLI reports in one line."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt, so the same clean-up runs."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line like every other error."""

    def error(self, message):
        _say(f"{self.prog}: error: {message}", sys.stderr)
        sys.exit(BAD_INPUT)


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return BAD_INPUT
    warnings.showwarning = _warning_line
    with _sigterm_as_interrupt():
        return _run(args)


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """A warning (a cache entry recomputed, say) as one line, like every error, on a
    line of its own above any progress bar."""
    from .format.errors import printable
    from .preview.progress import write_line

    write_line(printable(f"artprt: warning: {message}"), sys.stderr)


def _run(args):
    """The sub-command's exit code; whatever goes wrong with the input ends in one line."""
    from .format.files import inputs_guarded

    try:
        with inputs_guarded():  # no output replaces a file the command read
            return args.run(args) or 0
    except BrokenPipeError:  # the reader went away (``| head``): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ArtprtError, OSError) as exc:  # every bad-input error names its file or option
        _say(f"artprt: error: {_message(exc)}", sys.stderr)
        return BAD_INPUT
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get((exc.name or "").partition(".")[0])
        if extra is None:
            raise
        _say(f"artprt: error: artprt {args.command} needs the {extra!r} extra ({exc.name} is not installed): "
             f"pip install 'artprt[{extra}]'", sys.stderr)
        return BAD_INPUT
    except Terminated:
        _say("artprt: terminated", sys.stderr)
        return TERMINATED
    except KeyboardInterrupt:
        _say("artprt: interrupted", sys.stderr)
        return INTERRUPTED


def _message(exc):
    """The error's line; an options field is spelled as its flag."""
    options = sys.modules.get(f"{__package__}.exporter.options")  # loaded if one of its errors was raised
    if options is not None and isinstance(exc, options.OptionError):
        return f"{FLAGS.get(exc.field, '--' + exc.field.replace('_', '-'))} {exc.problem}"
    return str(exc)


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises :class:`Terminated` while the command runs (a second one is
    ignored, so the clean-up finishes); the old handler comes back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _terminate(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Terminated


def _say(text, stream=None):
    """Print a line that may hold names from files, escaped (``printable``)."""
    from .format.errors import printable

    print(printable(text), file=stream or sys.stdout)


def _finite(text):
    """argparse type of a float option: NaN and infinity are refused here, ranges by
    the options the command makes."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _parser():
    from .preview.camera import MAX_CROWD

    parser = _Parser(prog="artprt", description=(
        "Precomputed radiance transfer for skinned, animated glTF characters."))
    parser.add_argument("--version", action="version", version=f"artprt {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND", dest="command")

    inspect = commands.add_parser("inspect", help="what is in a glTF character or a .prt asset")
    inspect.add_argument("file", type=Path, help="a .glb, .gltf or .prt file")
    inspect.add_argument("--json", action="store_true", help="print JSON instead of text")
    inspect.set_defaults(run=run_inspect)

    validate = commands.add_parser("validate", help="check a .prt asset completely (exit 1 if invalid)")
    validate.add_argument("file", type=Path, help="a .prt file")
    validate.set_defaults(run=run_validate)

    pose = commands.add_parser("pose", help="write the skinned mesh of a clip at a time")
    pose.add_argument("file", type=Path, help="a .glb or .gltf file")
    pose.add_argument("--clip", help="clip name (default: the bind/rest pose)")
    pose.add_argument("--time", type=_finite, default=0.0, help="seconds into the clip")
    pose.add_argument("-o", "--output", type=Path, required=True, help="OUT.ply, OUT.obj or OUT.glb")
    pose.set_defaults(run=run_pose)

    sample = commands.add_parser("sample", help="write the procedural sample character")
    sample.add_argument("-o", "--output", type=Path, required=True, help="OUT.glb")
    sample.set_defaults(run=run_sample)

    bake = commands.add_parser("bake", help="bake SH transfer of training frames with Embree")
    bake.add_argument("file", type=Path, help="a .glb or .gltf file")
    _add_frame_options(bake)
    _add_baking_options(bake, "rays per vertex (default 256)")
    bake.add_argument("--seed", type=int, default=0, help="direction-set seed (default 0)")
    bake.add_argument("--directions", choices=["rotated", "shared"], default="rotated",
                      help="turn each vertex's direction set at random per frame (default), "
                           "or one set in every tangent frame")
    bake.add_argument("-o", "--output", type=Path, required=True, help="OUT.npz")
    bake.set_defaults(run=run_bake)

    export = commands.add_parser("export", help="bake, fit and compress a character into a .prt asset")
    export.add_argument("file", type=Path, help="a .glb or .gltf file")
    export.add_argument("-o", "--output", type=Path, required=True, help="OUT.prt")
    export.add_argument("--train", help="training clips, as --clips of bake (default: every clip)")
    export.add_argument("--validate", help="held-out clips: only reported, never used to choose")
    _add_baking_options(export, "training rays per vertex (default 256)")
    export.add_argument("--validate-rays", type=int, default=1024,
                        help="rays of the held-out ground truth (default 1024)")
    export.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    size = export.add_mutually_exclusive_group()
    size.add_argument("--budget-mb", type=float, help="smallest error within this many model MB (default 1)")
    size.add_argument("--target-error", type=float, help="smallest model within this estimated E")
    size.add_argument("--pca", help="A,V pose and vertex components by hand, or 'none' for the full linear model")
    export.add_argument("--layout", choices=["joint-blocks", "blocks", "global"], default="joint-blocks",
                        help="searched model: vertex blocks in the frames of their joints (default: on "
                             "RobotExpressive measured the most accurate of the three within 1 MB and within one "
                             "mesh's raw transfer, on held-out clips and on poses no clip holds), vertex blocks in "
                             "the character frame, or one vertex basis for the whole mesh, as the paper")
    export.add_argument("--prior", choices=["capsules", "none"], default="capsules",
                        help="capsules (default): the model learns what a capsule prior of the skeleton misses, "
                             "so that past the training poses shadows follow the bones (docs/USAGE.md); none: the "
                             "model alone, as before")
    export.add_argument("--lambda", dest="ridge", default="auto",
                        help="ridge λ in units of the mean feature variance, or auto (default)")
    export.add_argument("--features", choices=["matrix", "quaternion", "euler"], default="matrix",
                        help="pose features (default matrix: measured best)")
    export.add_argument("--folds", choices=["blocks", "clips"], default="blocks",
                        help="cross-validation holds out time blocks of every clip (default) or whole clips")
    export.add_argument("--augment", type=int,
                        help="also train on N dynamic poses made from the training clips (blends, joints moved "
                             "apart), baked like them: better on poses no clip holds (default: one per training "
                             "frame, which doubles the bake; 0 for none)")
    export.add_argument("--no-clips", action="store_true", help="leave the animation clips out of the asset")
    export.add_argument("--report", type=Path, help="also write the report as JSON here")
    export.set_defaults(run=run_export)

    play = commands.add_parser("play", help="render a clip of an exported character to a video")
    _add_exported_inputs(play)
    play.add_argument("--clip", required=True, help="clip name")
    _add_playback_options(play)
    play.add_argument("--compare", action="store_true",
                      help="ray-traced ground truth, artprt and unshadowed side by side, error maps below")
    play.add_argument("--truth-rays", type=int, default=256, help="rays of the ground truth (default 256)")
    play.add_argument("--max-frames", type=int, help="render at most N frames, evenly spread")
    play.add_argument("--crowd", type=int, metavar="N",
                      help=f"render N instances (at most {MAX_CROWD}) on a grid, each on its own clip (the "
                           "asset's clips in turn, --clip first) and phase, in one instanced draw")
    _add_local_bake_options(play, "bake cache folder for the ground truth")
    play.add_argument("-o", "--output", type=Path, required=True, help="OUT.mp4, OUT.gif, OUT.png (a still) or a folder")
    play.set_defaults(run=run_play)

    view = commands.add_parser("view", help="an interactive window: a clip, a light you turn, three shadings")
    _add_exported_inputs(view)
    view.add_argument("--clip", required=True, help="clip name")
    view.add_argument("--light", default="sky", help="as for play (default sky)")
    view.set_defaults(run=run_view)

    evaluate = commands.add_parser("evaluate", help="the asset and the baselines against ray-traced truth: "
                                                    "report.json and report.html")
    _add_exported_inputs(evaluate)
    evaluate.add_argument("--clips", help="held-out clips, as --clips of bake (default: the asset's validation clips)")
    evaluate.add_argument("--train", help="training clips (default: those the asset records)")
    evaluate.add_argument("--dynamic", type=int, default=0,
                          help="add N seeded poses no clip holds of each of two families: 'dynamic' (blends of two "
                               "clips, joints moved apart: what the export augments with) and 'walks' (every joint "
                               "on a random walk within its observed range: a family no export trains on)")
    evaluate.add_argument("--gt-rays", type=int, default=1024, help="rays of the ground truth (default 1024)")
    evaluate.add_argument("--baselines", default="all",
                          help="all (default), none, or some of unshadowed,static_ao,dynamic_ao,mean,linear,"
                               "pca_8_22,pca_15_500,capsule_ao,static_ao_capsule_ao,mean_capsule_ao,"
                               "capsule_traced,static_ao_capsule_traced,mean_capsule_traced")
    evaluate.add_argument("--train-frames", type=int, default=64,
                          help="training frames scored against ground truth, evenly spread (default 64)")
    evaluate.add_argument("--max-frames", type=int, help="score at most N held-out frames, evenly spread")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the dynamic poses (default 0)")
    evaluate.add_argument("--speed-frames", type=int, default=500,
                          help="frames of the runtime timing, 0 for none (default 500)")
    evaluate.add_argument("--no-images", action="store_true", help="plots only, no rendered frames")
    _add_local_bake_options(evaluate, "bake cache folder")
    evaluate.add_argument("-o", "--output", type=Path, required=True, help="report folder")
    evaluate.set_defaults(run=run_evaluate)

    web = commands.add_parser("web", help="serve the three.js sample page playing the character on 127.0.0.1")
    _add_exported_inputs(web)
    web.add_argument("--clip", help="clip to start with (default: the glTF's first)")
    web.add_argument("--light", default="sky", help="as for play (default sky)")
    web.add_argument("--port", type=int, default=8000, help="port on 127.0.0.1 (default 8000, 0: any free one)")
    web.add_argument("--no-browser", action="store_true", help="print the URL only, open no browser")
    web.set_defaults(run=run_web)

    demo = commands.add_parser("demo", help="export the sample character and play it under a moving light")
    demo.add_argument("-o", "--output", type=Path, default=Path("out/demo"), help="folder (default out/demo)")
    demo.add_argument("--jobs", type=int, help="bake threads (default: the cores)")
    demo.set_defaults(run=run_demo)
    return parser


def _add_playback_options(command):
    command.add_argument("--light", default="sky",
                         help="preset (sky, studio, overcast, sun), FILE.hdr/.exr, SH.json or a glTF with "
                              "EXT_lights_image_based (default sky)")
    command.add_argument("--rotate-light", action="store_true", help="turn the light once about +y over the clip")
    command.add_argument("--orbit", action="store_true", help="turn the camera once about the character")
    command.add_argument("--size", default="640x480", help="WxH in pixels, even numbers (default 640x480)")
    command.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")


def _add_baking_options(command, rays_help):
    """Options of every command that bakes: SH order, rays, where to trace, the cache."""
    command.add_argument("--order", type=int, default=4, help="SH order n, n² coefficients (default 4)")
    command.add_argument("--rays", type=int, default=256, help=rays_help)
    command.add_argument("--jobs", type=int, help="local threads (default: the cores this process may use)")
    command.add_argument("--scheduler", metavar="ADDRESS", help="bake on a dask.distributed cluster")
    _add_cache_options(command, "bake cache folder")


def _add_exported_inputs(command):
    """The two inputs of every command that works on an export: the glTF and its asset."""
    command.add_argument("file", type=Path, help="the .glb or .gltf the asset was exported from (its textures)")
    command.add_argument("asset", type=Path, help="the .prt asset")


def _add_local_bake_options(command, what):
    """Threads and cache of a command that bakes only on this machine (ground truth)."""
    command.add_argument("--jobs", type=int, help="bake threads (default: the cores)")
    _add_cache_options(command, what)


def _add_cache_options(command, what):
    caching = command.add_mutually_exclusive_group()
    caching.add_argument("--cache", type=Path, help=f"{what} (default: the user cache)")
    caching.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")


def _add_frame_options(command):
    command.add_argument("--clips", help="comma-separated NAME, NAME@START:END (seconds) or "
                                         "NAME@START%%:END%% (default: every clip); in a NAME, \\@ \\, and "
                                         "\\\\ stand for @ , and \\")
    command.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    command.add_argument("--stride", type=int, default=1, help="keep every N-th frame")
    command.add_argument("--max-frames", type=int, help="keep at most N frames, evenly spread")


def run_inspect(args):
    if is_prt(args.file):
        return inspect_prt(args.file, args.json)
    from .exporter import load_character

    summary = load_character(args.file).summary()
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    _say(f"{summary['file']}")
    _say(f"  {summary['vertices']} vertices, {summary['triangles']} triangles, "
         f"{summary['joints']} joints ({summary['nodes']} nodes), root joint {summary['root_joint']!r}, "
         f"up to {summary['influences']} influences per vertex")
    _say(f"  {len(summary['meshes'])} mesh primitives:")
    for m in summary["meshes"]:
        kind = "skinned" if m["skinned"] else "rigid"
        _say(f"    node {m['node']:>3} {m['name']!r}[{m['primitive']}]: "
             f"{m['vertices']} vertices, {m['triangles']} triangles, {kind}")
    _say(f"  {len(summary['clips'])} clips:")
    for c in summary["clips"]:
        _say(f"    {c['name']}: {c['duration']:.3f} s")
    for w in summary["warnings"]:
        _say(f"  warning: {w}")


def run_pose(args):
    from .exporter import load_character
    from .exporter.mesh_files import FORMATS, write_mesh

    if args.output.suffix.lower() not in FORMATS:
        raise UsageError(f"{args.output}: unknown mesh format (use {', '.join(FORMATS)})")
    _check_not_an_input(args.output, args.file)
    character = load_character(args.file)
    pose = character.clip(args.clip).sample(args.time) if args.clip else character.skeleton.rest_pose()
    positions, normals = character.rig.skin(pose)
    write_mesh(args.output, positions, normals, character.mesh.triangles)
    _say(f"wrote {args.output} ({len(positions)} vertices)")


def run_sample(args):
    from .samples.sample_character import write_sample_character

    write_sample_character(args.output)
    _say(f"wrote {args.output}")


def run_bake(args):
    from .exporter import load_character
    from .exporter.bake import BakeSettings, bake

    _check_output(args.output, ".npz")
    _check_not_an_input(args.output, args.file)
    jobs = _jobs(args)
    settings = BakeSettings(order=args.order, rays=args.rays, seed=args.seed, directions=args.directions)
    character = load_character(args.file)
    frames = _frames(args, character)
    cache = _cache(args)
    with _executor(args.scheduler) as executor:
        result = bake(character, frames, settings, jobs=jobs, executor=executor, cache=cache)
    result.save(args.output)
    _say(f"baked {len(frames)} frames of {character.mesh.vertex_count} vertices at {settings.rays} rays "
         f"({result.cached_frames} from the cache, {result.repeated_frames} repeated poses) in "
         f"{result.seconds:.1f} s, {result.rays_per_second / 1e6:.2f} Mrays/s; wrote {args.output}")


def _check_output(path, suffix, option="-o"):
    """Refuse an output path that could not be written, before any work is done."""
    if path.suffix.lower() != suffix:
        raise UsageError(f"{option} {path}: the output is written as {suffix}")
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name ending in {suffix}")
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UsageError(f"{option} {path}: {blocking} is a file, not a folder")


def _check_not_an_input(path, *inputs, option="-o"):
    """Refuse to write over an input or a file a glTF input names (its buffers and
    images), whatever path names it (symlinks, ``./``, hard links), and anything but a
    regular file, before any work: ``pose X.gltf -o X.bin`` would replace the geometry.
    (Every write checks again against each file the command has read: ``format.files``.)"""
    from .format.files import check_writable

    try:
        if not path.is_dir():  # a folder of frames, for play
            check_writable(path)
    except OSError as exc:
        raise UsageError(f"{option} {exc}") from None
    for source in [named for given in inputs for named in (given, *_files_named_by(given))]:
        try:
            same = os.path.samefile(path, source)
        except OSError:  # one of them does not exist (yet): not the same file
            same = False
        if same:
            raise UsageError(f"{option} {path}: is the input {source}; write to another file")


def _files_named_by(source):
    """The external files a glTF's buffers and images name (none for other files)."""
    from urllib.parse import unquote, urlsplit

    from .exporter.gltf_document import Document

    if Path(source).suffix.lower() not in GLTF_SUFFIXES:
        return []
    doc = Document.load(source)  # the reader's own checks: a bad file fails here as it would later
    uris = [entry.get("uri") for key in ("buffers", "images") for entry in doc.list(key) if isinstance(entry, dict)]
    return [Path(source).parent / unquote(urlsplit(uri).path)
            for uri in uris if isinstance(uri, str) and not uri.startswith("data:")]


def _jobs(args):
    """Local threads for the bake: ``--jobs``, or the cores this process may run on
    (its affinity, not the machine's count)."""
    if getattr(args, "scheduler", None) and args.jobs is not None:  # only bake and export have --scheduler
        raise UsageError("--jobs sets local threads; with --scheduler the cluster's workers bake")
    if args.jobs is not None:
        if args.jobs < 1:
            raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
        return args.jobs
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _cache(args):
    """The bake cache of ``--cache`` (default: the user's), or None for ``--no-cache``."""
    from .exporter.bake_cache import BakeCache, default_cache_folder

    if args.no_cache:
        return None
    folder = args.cache or default_cache_folder()
    try:
        return BakeCache(folder)
    except OSError as exc:
        raise UsageError(f"--cache {folder}: cannot use it as a cache folder ({exc.strerror or exc})") from None


def _frames(args, character):
    from .exporter.frames import SpanError, check_frame_options, parse_clip_list, select_samples

    check_frame_options(args.fps, args.stride, args.max_frames)  # an OptionError names the flag
    try:
        spans = parse_clip_list(args.clips) if args.clips is not None else None
        return select_samples(character, spans, args.fps, args.stride, args.max_frames)
    except SpanError as exc:
        raise UsageError(str(exc)) from None


@contextmanager
def _executor(address):
    """The executor of a dask.distributed client at ``address``, or None (local threads)."""
    if address is None:
        yield None
        return
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed: pip install 'artprt[cluster]'") from None
    try:
        _probe(address)
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler {address}: cannot connect ({exc})") from None
    with client:
        yield client.get_executor()


def _probe(address):
    """Fail in a moment, not after dask's retries, when nothing listens at a TCP address."""
    import socket

    from distributed.comm import get_address_host_port

    try:
        host, port = get_address_host_port(address)
    except ValueError:
        return  # not host:port (a scheme dask resolves itself)
    socket.create_connection((host, port), timeout=5).close()


def is_prt(path):
    """A .prt by suffix, or any non-glTF file that starts like a safetensors container."""
    suffix = path.suffix.lower()
    if suffix == ".prt":
        return True
    if suffix in GLTF_SUFFIXES or not path.is_file():  # a FIFO would block the sniffing read
        return False
    try:
        with open(path, "rb") as handle:
            return handle.read(9)[8:] == b"{"
    except OSError:
        return False


def inspect_prt(path, as_json):
    from .format import read_asset
    from .format.inspect import asset_summary

    summary = asset_summary(read_asset(path))
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    _say(f"{summary['file']}: artprt asset, schema version {summary['schema_version']}, "
         f"{summary['bytes']} bytes (header {summary['header_bytes']})")
    _say("  bytes by group: " + ", ".join(f"{g} {b}" for g, b in summary["groups"].items() if b))
    _say(f"  {len(summary['tensors'])} tensors:")
    for t in summary["tensors"]:
        note = "" if t["known"] else "  (unknown, ignored)"
        _say(f"    {t['name']:<40} {t['dtype']:<4} {str(t['shape']):<18} {t['bytes']:>10}{note}")
    _say("  metadata:")
    for key, value in summary["metadata"].items():
        if key not in ("errors", "skeleton"):
            _say(f"    {key}: {json.dumps(value)[:160]}")
    errors = summary["metadata"].get("errors")
    _say(f"  error summary: {json.dumps(errors) if errors else 'none recorded'}")


def run_validate(args):
    from .format import validate_asset

    if args.file.suffix.lower() in GLTF_SUFFIXES:
        raise UsageError(f"{args.file}: validate checks .prt assets; glTF files are checked by inspect")
    problems = validate_asset(args.file)
    for problem in problems:
        _say(problem)
    if problems:
        return INVALID
    _say(f"{args.file}: ok")


def run_export(args):
    from .exporter import GltfError
    from .exporter.export import ExportOptions, export
    from .format import FormatError
    from .format.atomic import write_atomic

    _check_output(args.output, ".prt")
    _check_not_an_input(args.output, args.file)
    if args.report:
        _check_output(args.report, ".json", "--report")
        _check_not_an_input(args.report, args.file, option="--report")
    jobs = _jobs(args)
    options = ExportOptions(
        train=_spans("--train", args.train), validate=_spans("--validate", args.validate),
        order=args.order, rays=args.rays, validate_rays=args.validate_rays, fps=args.fps,
        pca=_pca(args.pca), budget_mb=args.budget_mb, target_error=args.target_error, ridge=_ridge(args.ridge),
        features=args.features, folds=args.folds, store_clips=not args.no_clips, augment=args.augment,
        layout=args.layout, prior=args.prior)
    cache = _cache(args)
    try:
        with _executor(args.scheduler) as executor:
            report = export(args.file, args.output, options, jobs=jobs, executor=executor, cache=cache)
    except (GltfError, FormatError):
        raise  # they name their file and field already; main reports them
    except ValueError as exc:  # no model meets the budget, and the like
        raise UsageError(f"{args.file}: {exc}") from None
    if args.report:
        write_atomic(args.report, (json.dumps(report, indent=2) + "\n").encode())
    _print_export(report)


def run_play(args):
    from .samples.playback import PlaybackOptions, play

    _check_not_an_input(args.output, args.file, args.asset)
    options = PlaybackOptions(clip=args.clip, light=args.light, rotate_light=args.rotate_light, orbit=args.orbit,
                              size=_size(args.size), fps=args.fps, compare=args.compare, truth_rays=args.truth_rays,
                              frames=args.max_frames, jobs=_jobs(args), crowd=args.crowd or 0,
                              cache=_cache(args) if args.compare else None)
    summary = play(args.file, args.asset, args.output, options)
    extra = f", shaded error {summary['shaded_error']:.3f}" if "shaded_error" in summary else ""
    crowd = f" ({summary['instances']} instances)" if args.crowd else ""
    _say(f"played {summary['frames']} frames of {summary['clip']}{crowd} under {summary['light']}{extra}; "
         f"wrote {args.output}")


def run_view(args):
    from .samples.viewer import view

    view(args.file, args.asset, args.clip, args.light)


def run_web(args):
    from .samples.web_server import WebError, serve

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be from 0 to 65535, got {args.port}")
    try:
        serve(args.file, args.asset, args.light, args.clip, args.port, not args.no_browser,
              say=lambda text: (_say(text), sys.stdout.flush()))
    except WebError as exc:
        raise UsageError(str(exc)) from None


def run_evaluate(args):
    from .exporter.evaluate import EvaluateOptions, evaluate

    options = EvaluateOptions(
        held_out=_spans("--clips", args.clips), train=_spans("--train", args.train), dynamic=args.dynamic,
        gt_rays=args.gt_rays, baselines=_baselines(args.baselines), train_frames=args.train_frames,
        max_frames=args.max_frames, seed=args.seed, speed_frames=args.speed_frames, images=not args.no_images,
        jobs=_jobs(args), cache=_cache(args))
    report = evaluate(args.file, args.asset, args.output, options)
    _print_evaluation(report, args.output)


def _spans(option, text):
    from .exporter.frames import SpanError, parse_clip_list

    try:
        return parse_clip_list(text) if text else None
    except SpanError as exc:
        raise UsageError(f"{option}: {exc}") from None


def _baselines(text):
    from .exporter.baselines import BASELINES

    names = {"all": BASELINES, "none": ()}.get(text.strip().lower())
    if names is not None:
        return names
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if not names or any(name not in BASELINES for name in names):
        raise UsageError(f"--baselines {text}: give all, none or some of {', '.join(BASELINES)}")
    return names


def _print_evaluation(report, folder):
    sets = [name for name in ("training", "held_out", "dynamic", "walks") if report["frames"].get(name)]
    _say(f"wrote {Path(folder) / 'report.html'} and report.json")
    width = max(len(row["label"]) for row in report["methods"].values())
    _say(f"  {'method':<{width}}" + "".join(f"{'E ' + s.replace('_', '-'):>14}" for s in sets) + f"{'model bytes':>14}")
    for row in report["methods"].values():
        _say(f"  {row['label']:<{width}}" + "".join(f"{row[s]['error']:>14.4f}" for s in sets)
             + f"{row['model_bytes']:>14,}")
    if report["noise"]:
        _say(f"  baker noise at {report['noise']['rays']} rays: E {report['noise']['error']:.4f}")


def run_demo(args):
    from .samples.demo import demo

    summary = demo(args.output, jobs=_jobs(args))
    for name, path in summary["files"].items():
        _say(f"{name:>8}: {path}")


def _size(text):
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size {text}: write WxH, e.g. 640x480") from None
    return width, height


def _pca(text):
    if text is None or text.strip().lower() == "none":
        return None if text is None else "none"
    try:
        a, v = (int(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"--pca {text}: write A,V (two whole numbers) or none") from None
    return a, v


def _ridge(text):
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--lambda {text}: give auto or a number") from None
    return value


def _vertex_row(report):
    """How the model reduces the vertices: its blocks, or one basis of v′ components."""
    blocks = report.get("blocks")
    if not blocks:
        return "v′ vertex components", report["vertex_components"]
    where = "vertex blocks in joint frames" if blocks.get("joint_frames") else "vertex blocks"
    return where, (f"{blocks['block_count']} of {blocks['block_size']}, each R {blocks['block_pose_components']} "
                             f"pose directions and K {report['vertex_components']} vertex components")


def _print_export(report):
    rows = [("training frames", report["training_frames"]), ("λ (ridge)", f"{report['ridge']:.3g}"),
            ("a′ pose components", report["pose_components"]), _vertex_row(report)]
    rows += [("quantization", ", ".join(f"{k.split('/')[1]} {v}" for k, v in report["encodings"].items()) or "float32"),
             ("E training", f"{report['training_error']:.4f}"),
             ("E cross-validated", f"{report['cross_validation_error']:.4f}")]
    if "held_out_clip_cv_error" in report:
        forms = report.get("form_held_out_clip_cv_errors")
        beside = f"  (capsule prior {forms['capsule prior']:.4f}, no prior {forms['no prior']:.4f})" if forms else ""
        rows.append(("E cross-validated, a clip left out", f"{report['held_out_clip_cv_error']:.4f}{beside}"))
    if "validation_error" in report:
        rows.append((f"E held-out ({report['validation_frames']} frames, {report['validation_rays']} rays)",
                     f"{report['validation_error']:.4f}  (mean transfer: "
                     f"{report['mean_transfer_validation_error']:.4f})"))
    rows += [("model bytes", f"{report['model_bytes']:,}"), ("total bytes", f"{report['total_bytes']:,}"),
             ("bake / fit seconds", f"{report['bake_seconds']:.1f} / {report['fit_seconds']:.1f}"),
             ("seconds by stage", ", ".join(f"{name} {seconds:.1f}" for name, seconds in report["stage_seconds"].items()))]
    if "static_transfer" in report:
        rows.insert(0, ("static transfer", report["static_transfer"]))
    width = max(len(name) for name, _ in rows)
    _say(f"wrote {report['output']}")
    for name, value in rows:
        _say(f"  {name:<{width}}  {value}")
