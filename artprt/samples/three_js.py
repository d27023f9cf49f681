"""Where ``artprt web`` finds artprt-three (the npm package, shipped in the wheel) and
the three.js its lock file pins.

three.js is not in the repository or the wheel. A checkout that ran ``npm ci`` in
artprt-three uses its ``node_modules``; otherwise the first ``artprt web`` fetches the
pinned tarball from the npm registry (``$npm_config_registry``, else registry.npmjs.org)
with Python alone, checks it against the lock file's sha512, and unpacks it into the
cache folder, which later runs use offline. No npm, no step by the user.
"""

import base64
import hashlib
import json
import os
import sys
import tarfile
import tempfile
import urllib.request
from pathlib import Path

from ..format.errors import ArtprtError

HERE = Path(__file__).resolve().parent
# installed: artprt/three (package data); a checkout (editable install): the repository's artprt-three
PACKAGE_CANDIDATES = (HERE.parent / "three", HERE.parent.parent / "artprt-three")
REGISTRY = "https://registry.npmjs.org/"
CHUNK = 1 << 16


def _note(text):
    print(text, file=sys.stderr, flush=True)


class ThreeError(ArtprtError):
    """three.js cannot be had, in one line naming what to do."""


def package_root():
    """The artprt-three folder (package.json, src/)."""
    for folder in PACKAGE_CANDIDATES:
        if folder.joinpath("package.json").is_file():
            return folder
    raise ThreeError(f"{PACKAGE_CANDIDATES[0]}: artprt-three is missing from this installation (reinstall artprt)")


def pinned():
    """``(version, integrity)`` of three.js in artprt-three's package-lock.json."""
    lock = package_root() / "package-lock.json"
    try:
        entry = json.loads(lock.read_text(encoding="utf-8"))["packages"]["node_modules/three"]
        return entry["version"], entry["integrity"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ThreeError(f"{lock}: cannot read three.js's pin ({exc})") from None


def cache_folder():
    """``$ARTPRT_CACHE/web`` or the user's cache folder (``$XDG_CACHE_HOME``, ``~/.cache``)/artprt/web."""
    if os.environ.get("ARTPRT_CACHE"):
        return Path(os.environ["ARTPRT_CACHE"]) / "web"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "artprt" / "web"


def _is_three(folder, version):
    try:
        return json.loads((folder / "package.json").read_text(encoding="utf-8")).get("version") == version \
            and (folder / "build" / "three.module.js").is_file()
    except (OSError, ValueError, AttributeError):
        return False


def three_root(say=_note):
    """The folder of the pinned three.js (``build/``, ``examples/jsm/``), fetched into
    the cache on first use (saying so on stderr)."""
    version, integrity = pinned()
    local = package_root() / "node_modules" / "three"
    if _is_three(local, version):
        return local
    target = cache_folder() / f"three-{version}"
    if not _is_three(target, version):
        try:
            fetch(version, integrity, target, say)
        except (OSError, tarfile.TarError) as exc:
            raise ThreeError(f"{target.parent}: cannot unpack three.js into the cache "
                             f"({getattr(exc, 'strerror', None) or exc}); set ARTPRT_CACHE to a folder you can write") from None
    return target


def tarball_url(version):
    registry = os.environ.get("npm_config_registry") or REGISTRY
    return f"{registry.rstrip('/')}/three/-/three-{version}.tgz"


def fetch(version, integrity, target, say=_note):
    """Download three.js ``version``, check its sha512 ``integrity`` (npm's ``sha512-…``),
    unpack it into ``target`` (written beside it, then renamed: never half there)."""
    url = tarball_url(version)
    target.parent.mkdir(parents=True, exist_ok=True)
    say(f"fetching three.js {version} (once, pinned by artprt-three's package-lock.json) from {url}")
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".three-") as work:
        archive = Path(work) / "three.tgz"
        try:
            _download(url, archive)
        except (OSError, ValueError) as exc:  # URLError is an OSError
            raise ThreeError(f"{url}: cannot fetch three.js {version} ({getattr(exc, 'reason', None) or exc}); "
                             f"connect once, or run npm ci in {package_root()}") from None
        digest = "sha512-" + base64.b64encode(hashlib.sha512(archive.read_bytes()).digest()).decode()
        if digest != integrity:
            raise ThreeError(f"{url}: the tarball's sha512 is not the lock file's ({digest[:24]}… against {integrity[:24]}…)")
        unpacked = Path(work) / "unpacked"
        with tarfile.open(archive) as tar:
            tar.extractall(unpacked, filter="data")  # no links out, no absolute paths
        try:
            (unpacked / "package").rename(target)
        except OSError:  # another run got there first
            if not _is_three(target, version):
                raise
    say(f"three.js {version} is in {target}")


def _download(url, path):
    """``url`` into ``path``, with progress on a terminal."""
    with urllib.request.urlopen(url, timeout=60) as response, path.open("wb") as out:
        total, done = int(response.headers.get("Content-Length") or 0), 0
        while chunk := response.read(CHUNK):
            out.write(chunk)
            done += len(chunk)
            if sys.stderr.isatty() and total:
                print(f"\r  {done / 1e6:.1f} of {total / 1e6:.1f} MB", end="", file=sys.stderr, flush=True)
        if sys.stderr.isatty() and total:
            print(file=sys.stderr)

