"""``artprt web``: the three.js sample page (``samples/web``) and a character's files,
served on 127.0.0.1 by the standard library's HTTP server.

The page reads its ``config.json``: the glTF and the .prt to load (under ``/asset/``),
the clip to start with and the light as world RGB SH, which Python makes from any
``--light`` the other commands take, so the page needs no light loaders of its own.
Only the page's files, the pinned three.js modules (``npm ci`` in ``samples/web``)
and the character's own files are served; every other path is a 404.
"""

import json
import threading
import webbrowser
from functools import partial
from http import HTTPStatus
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

from ..format.errors import ArtprtError

WEB_ROOT = Path(__file__).resolve().parent / "web"
THREE = WEB_ROOT / "node_modules" / "three"
PAGE_SUFFIXES = {".html": "text/html", ".js": "text/javascript", ".json": "application/json"}
ASSET_TYPES = {".glb": "model/gltf-binary", ".gltf": "model/gltf+json", ".prt": "application/octet-stream",
               ".bin": "application/octet-stream", ".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
               ".webp": "image/webp", ".ktx2": "image/ktx2"}


class WebError(ArtprtError):
    """Bad ``artprt web`` input, in one line naming the file."""


def page_config(source, asset, light="sky", clip=None):
    """What the page loads (``config.json``) and the files it may fetch, after checking
    that ``asset`` was exported from ``source`` and holds ``clip``: ``(config, files)``
    with ``files`` mapping each URL path under ``/asset/`` to a file."""
    from ..exporter.light_sources import load_lighting
    from ..runtime.character import open_exported

    source, asset = Path(source), Path(asset)
    if not THREE.joinpath("build", "three.module.js").is_file():
        raise WebError(f"{THREE}: three.js is missing; run npm ci in {WEB_ROOT}")
    if source.suffix.lower() not in (".glb", ".gltf"):
        raise WebError(f"{source}: the page loads a .glb or .gltf file")
    character = open_exported(source, asset, WebError)
    if clip is not None and clip not in character.clips:
        raise WebError(f"{asset}: no clip {clip!r} (clips: {', '.join(character.clips) or 'none'})")
    lighting = load_lighting(light, order=character.sh_order)
    files = {source.name: source, asset.name: asset}
    files.update(_gltf_resources(source))
    config = {"title": f"{character.name} ({asset.name})", "glb": f"asset/{quote(source.name)}",
              "prt": f"asset/{quote(asset.name)}", "clip": clip, "light_name": str(light),
              "light": lighting.coefficients.tolist()}
    return config, files


def _gltf_resources(source):
    """The relative buffer and image files a .gltf names, in its folder (none for .glb)."""
    if source.suffix.lower() != ".gltf":
        return {}
    try:
        document = json.loads(source.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise WebError(f"{source}: cannot read the glTF's JSON ({exc})") from None
    folder, files = source.parent.resolve(), {}
    for entry in (document.get("buffers") or []) + (document.get("images") or []):
        uri = entry.get("uri") if isinstance(entry, dict) else None
        if not isinstance(uri, str) or ":" in uri or uri.startswith("/"):
            continue  # data URIs and anything absolute stay out
        path = (folder / unquote(uri)).resolve()
        if path.is_relative_to(folder) and path.is_file():
            files[unquote(uri)] = path
    return files


def _page_file(path):
    """The page's file a URL path names, or None: under the web folder, with a page
    suffix, and in node_modules only three.js's."""
    target = (WEB_ROOT / path.lstrip("/")).resolve()
    if target.suffix not in PAGE_SUFFIXES or not target.is_relative_to(WEB_ROOT) or not target.is_file():
        return None
    parts = target.relative_to(WEB_ROOT).parts
    if parts[0] == "node_modules" and parts[:2] != ("node_modules", "three"):
        return None
    return target


class _Handler(SimpleHTTPRequestHandler):
    """GET and HEAD of the page's files, ``config.json`` and the character's files."""

    def __init__(self, *args, config, files, **kwargs):
        self.config, self.files = config, files
        super().__init__(*args, directory=str(WEB_ROOT), **kwargs)

    def send_head(self):
        path = unquote(urlsplit(self.path).path)
        if path in ("/", "/index.html"):
            return self._file(WEB_ROOT / "index.html", "text/html")
        if path == "/config.json":
            return self._bytes(json.dumps(self.config).encode(), "application/json")
        if path.startswith("/asset/") and path[len("/asset/"):] in self.files:
            target = self.files[path[len("/asset/"):]]
            return self._file(target, ASSET_TYPES.get(target.suffix.lower(), "application/octet-stream"))
        target = _page_file(path)
        if target is not None:
            return self._file(target, PAGE_SUFFIXES[target.suffix])
        self.send_error(HTTPStatus.NOT_FOUND)
        return None

    def _file(self, path, kind):
        try:
            data = path.read_bytes()
        except OSError:
            self.send_error(HTTPStatus.NOT_FOUND)
            return None
        return self._bytes(data, kind)

    def _bytes(self, data, kind):
        from io import BytesIO

        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        # cross-origin isolated (everything is same-origin), so performance.now() has
        # microseconds for the frame times, not 0.1 ms
        self.send_header("Cross-Origin-Opener-Policy", "same-origin")
        self.send_header("Cross-Origin-Embedder-Policy", "require-corp")
        self.end_headers()
        return BytesIO(data)

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass  # quiet: the command prints its URL, not every request


def make_server(source, asset, light="sky", clip=None, port=0):
    """A ThreadingHTTPServer on 127.0.0.1 (``port`` 0: any free port) serving the page for
    ``source`` and ``asset``; ``server.url`` is its address. Call ``serve_forever``."""
    config, files = page_config(source, asset, light, clip)
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port), partial(_Handler, config=config, files=files))
    except OSError as exc:
        raise WebError(f"--port {port}: cannot listen on 127.0.0.1 ({exc.strerror or exc})") from None
    server.url = f"http://127.0.0.1:{server.server_address[1]}/"
    return server


def serve(source, asset, light="sky", clip=None, port=8000, open_browser=True, say=print):
    """Serve until interrupted, after printing the URL (and opening a browser when one
    is available and ``open_browser``)."""
    server = make_server(source, asset, light, clip, port)
    say(f"serving {Path(source).name} with {Path(asset).name} at {server.url} (Ctrl-C stops)")
    if open_browser and _browser_available():
        threading.Thread(target=webbrowser.open, args=(server.url,), daemon=True).start()
    try:
        server.serve_forever()
    finally:
        server.server_close()


def _browser_available():
    """Whether ``webbrowser`` would open a graphical browser (not a text one in this terminal)."""
    import os
    import sys

    if sys.platform in ("darwin", "win32") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        try:
            webbrowser.get()
            return True
        except webbrowser.Error:
            return False
    return False
