"""The ``artprt`` command: thin sub-commands over public functions.

Bad input ends with one line on stderr naming the file and what is wrong, and exit
code 2; no traceback reaches the user.
"""

import argparse
import json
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
    return parser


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
