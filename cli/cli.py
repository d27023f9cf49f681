"""The ``artprt`` command: thin sub-commands over public functions.

Bad input ends with one line on stderr naming the file and what is wrong, and exit
code 2; no traceback reaches the user.
"""

import argparse
import json
import os
import sys
from pathlib import Path

from . import __version__

BAD_INPUT = 2
INVALID = 1
GLTF_SUFFIXES = (".glb", ".gltf")


class UsageError(Exception):
    """An input problem the CLI reports in one line."""


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return BAD_INPUT
    from .exporter import GltfError
    from .format import FormatError

    try:
        return args.run(args) or 0
    except BrokenPipeError:  # the reader went away (``| head``): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UsageError, GltfError, FormatError, OSError) as exc:
        print(f"artprt: error: {exc}", file=sys.stderr)
        return BAD_INPUT
    except KeyboardInterrupt:
        print("artprt: interrupted", file=sys.stderr)
        return 130


def _parser():
    parser = argparse.ArgumentParser(prog="artprt", description=(
        "Precomputed radiance transfer for skinned, animated glTF characters."))
    parser.add_argument("--version", action="version", version=f"artprt {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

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
    pose.add_argument("--time", type=float, default=0.0, help="seconds into the clip")
    pose.add_argument("-o", "--output", type=Path, required=True, help="OUT.ply, OUT.obj or OUT.glb")
    pose.set_defaults(run=run_pose)

    sample = commands.add_parser("sample", help="write the procedural sample character")
    sample.add_argument("-o", "--output", type=Path, required=True, help="OUT.glb")
    sample.set_defaults(run=run_sample)

    bake = commands.add_parser("bake", help="bake SH transfer of training frames with Embree")
    bake.add_argument("file", type=Path, help="a .glb or .gltf file")
    _add_frame_options(bake)
    bake.add_argument("--order", type=int, default=4, help="SH order n, n² coefficients (default 4)")
    bake.add_argument("--rays", type=int, default=256, help="rays per vertex (default 256)")
    bake.add_argument("--seed", type=int, default=0, help="direction-set seed (default 0)")
    bake.add_argument("--directions", choices=["rotated", "shared"], default="rotated",
                      help="turn each vertex's direction set at random per frame (default), "
                           "or one set in every tangent frame")
    bake.add_argument("--jobs", type=int, help="local threads (default: the cores this process may use)")
    bake.add_argument("--scheduler", metavar="ADDRESS", help="bake on a dask.distributed cluster")
    caching = bake.add_mutually_exclusive_group()
    caching.add_argument("--cache", type=Path, help="bake cache folder (default: the user cache)")
    caching.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    bake.add_argument("-o", "--output", type=Path, required=True, help="OUT.npz")
    bake.set_defaults(run=run_bake)
    return parser


def _add_frame_options(command):
    command.add_argument("--clips", help="comma-separated NAME, NAME@START:END (seconds) or "
                                         "NAME@START%%:END%% (default: every clip)")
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
    print(f"{summary['file']}")
    print(f"  {summary['vertices']} vertices, {summary['triangles']} triangles, "
          f"{summary['joints']} joints ({summary['nodes']} nodes), root joint {summary['root_joint']!r}, "
          f"up to {summary['influences']} influences per vertex")
    print(f"  {len(summary['meshes'])} mesh primitives:")
    for m in summary["meshes"]:
        kind = "skinned" if m["skinned"] else "rigid"
        print(f"    node {m['node']:>3} {m['name']!r}[{m['primitive']}]: "
              f"{m['vertices']} vertices, {m['triangles']} triangles, {kind}")
    print(f"  {len(summary['clips'])} clips:")
    for c in summary["clips"]:
        print(f"    {c['name']}: {c['duration']:.3f} s")
    for w in summary["warnings"]:
        print(f"  warning: {w}")


def run_pose(args):
    from .exporter import load_character
    from .exporter.mesh_files import FORMATS, write_mesh

    if args.output.suffix.lower() not in FORMATS:
        raise UsageError(f"{args.output}: unknown mesh format (use {', '.join(FORMATS)})")
    character = load_character(args.file)
    pose = character.clip(args.clip).sample(args.time) if args.clip else character.skeleton.rest_pose()
    positions, normals = character.rig.pose(pose)
    write_mesh(args.output, positions, normals, character.mesh.triangles)
    print(f"wrote {args.output} ({len(positions)} vertices)")


def run_sample(args):
    from .samples.sample_character import write_sample_character

    write_sample_character(args.output)
    print(f"wrote {args.output}")


def run_bake(args):
    from .exporter import load_character
    from .exporter.bake import BakeSettings, bake
    from .exporter.bake_cache import BakeCache, default_cache_folder

    _check_output(args.output, ".npz")
    if args.scheduler and args.jobs is not None:
        raise UsageError("--jobs sets local threads; with --scheduler the cluster's workers bake")
    try:
        settings = BakeSettings(order=args.order, rays=args.rays, seed=args.seed,
                                directions=args.directions)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    character = load_character(args.file)
    frames = _frames(args, character)
    cache = None if args.no_cache else _cache(args.cache or default_cache_folder(), BakeCache)
    with _executor(args.scheduler) as executor:
        result = bake(character, frames, settings, jobs=args.jobs or _cores(), executor=executor, cache=cache)
    result.save(args.output)
    print(f"baked {len(frames)} frames of {character.mesh.vertex_count} vertices at {settings.rays} rays "
          f"({result.cached_frames} from the cache, {result.repeated_frames} repeated poses) in "
          f"{result.seconds:.1f} s, {result.rays_per_second / 1e6:.2f} Mrays/s; wrote {args.output}")


def _check_output(path, suffix):
    """Refuse an output path that could not be written, before any work is done."""
    if path.suffix.lower() != suffix:
        raise UsageError(f"{path}: the output is written as {suffix}")
    if path.is_dir():
        raise UsageError(f"{path}: is a folder; give a file name ending in {suffix}")


def _cache(folder, make):
    try:
        return make(folder)
    except OSError as exc:
        raise UsageError(f"--cache {folder}: cannot use it as a cache folder ({exc.strerror or exc})") from None


def _cores():
    """The cores this process may run on (its affinity, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _frames(args, character):
    from .exporter.frames import SpanError, check_frame_options, parse_clip_list, select_frames

    try:
        check_frame_options(args.fps, args.stride, args.max_frames)
    except SpanError as exc:
        raise UsageError(f"--{exc}") from None
    try:
        spans = parse_clip_list(args.clips) if args.clips is not None else None
        return select_frames(character, spans, args.fps, args.stride, args.max_frames)
    except SpanError as exc:
        raise UsageError(str(exc)) from None


class _executor:
    """The executor of a dask.distributed client at ``address``, or None (local threads)."""

    def __init__(self, address):
        self.address, self.client = address, None

    def __enter__(self):
        if self.address is None:
            return None
        try:
            from distributed import Client
        except ImportError:
            raise UsageError("--scheduler needs dask.distributed: pip install 'artprt[cluster]'") from None
        try:
            _probe(self.address)
            self.client = Client(self.address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--scheduler {self.address}: cannot connect ({exc})") from None
        return self.client.get_executor()

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()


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
    if suffix in GLTF_SUFFIXES:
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
    print(f"{summary['file']}: artprt asset, schema version {summary['schema_version']}, "
          f"{summary['bytes']} bytes (header {summary['header_bytes']})")
    print("  bytes by group: " + ", ".join(f"{g} {b}" for g, b in summary["groups"].items() if b))
    print(f"  {len(summary['tensors'])} tensors:")
    for t in summary["tensors"]:
        note = "" if t["known"] else "  (unknown, ignored)"
        print(f"    {t['name']:<40} {t['dtype']:<4} {str(t['shape']):<18} {t['bytes']:>10}{note}")
    print("  metadata:")
    for key, value in summary["metadata"].items():
        if key not in ("errors", "skeleton"):
            print(f"    {key}: {json.dumps(value)[:160]}")
    errors = summary["metadata"].get("errors")
    print(f"  error summary: {json.dumps(errors) if errors else 'none recorded'}")


def run_validate(args):
    from .format import validate_asset

    if args.file.suffix.lower() in GLTF_SUFFIXES:
        raise UsageError(f"{args.file}: validate checks .prt assets; glTF files are checked by inspect")
    problems = validate_asset(args.file)
    for problem in problems:
        print(problem)
    if problems:
        return INVALID
    print(f"{args.file}: ok")
