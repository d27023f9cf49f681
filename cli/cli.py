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


class UsageError(Exception):
    """An input problem the CLI reports in one line."""


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return BAD_INPUT
    from .exporter import GltfError

    try:
        return args.run(args) or 0
    except (UsageError, GltfError, OSError) as exc:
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

    inspect = commands.add_parser("inspect", help="what is in a glTF character")
    inspect.add_argument("file", type=Path, help="a .glb or .gltf file")
    inspect.add_argument("--json", action="store_true", help="print JSON instead of text")
    inspect.set_defaults(run=run_inspect)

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
