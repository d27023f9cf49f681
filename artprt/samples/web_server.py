"""``artprt web``: the three.js sample page (``samples/web``) and a character's files,
served on 127.0.0.1 by the standard library's HTTP server.

The page reads its ``config.json``: the glTF and the .prt to load (under ``/asset/``),
the clip to start with and the light as world RGB SH, which Python makes from any
``--light`` the other commands take, so the page needs no light loaders of its own.
It imports three.js (``/three/``, the version artprt-three's lock file pins, fetched
once into a cache: ``three_js``) and artprt-three (``/artprt-three/``) through an
import map, as any app without a bundler would. Only those files, the page's own and
the character's are served; every other path is a 404. Each failed request is one line
on stderr, never a traceback.
"""

import json
import sys
import threading
import webbrowser
from functools import partial
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

from ..format.errors import ArtprtError
from ..format.files import read_regular
from .three_js import ThreeError, package_root, three_root

WEB_ROOT = Path(__file__).resolve().parent / "web"
TYPES = {".html": "text/html", ".js": "text/javascript", ".json": "application/json", ".css": "text/css"}
ASSET_TYPES = {".glb": "model/gltf-binary", ".gltf": "model/gltf+json", ".prt": "application/octet-stream",
               ".bin": "application/octet-stream", ".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
               ".webp": "image/webp", ".ktx2": "image/ktx2"}
THREE_FOLDERS = (("build",), ("examples", "jsm"))  # what an app imports of three.js
MAX_PATH = 1024


class WebError(ArtprtError):
    """Bad ``artprt web`` input, in one line naming the file."""


def page_config(source, asset, light="sky", clip=None):
    """What the page loads (``config.json``) and the files it may fetch, after checking
    that ``asset`` was exported from ``source`` and holds ``clip``: ``(config, files)``
    with ``files`` mapping each URL path under ``/asset/`` to a file."""
    from ..exporter.light_sources import load_light_source
    from ..runtime.character import open_exported

    source, asset = Path(source), Path(asset)
    if source.suffix.lower() not in (".glb", ".gltf"):
        raise WebError(f"{source}: the page loads a .glb or .gltf file")
    character = open_exported(source, asset, WebError)
    if clip is not None and clip not in character.clips:
        raise WebError(f"{asset}: no clip {clip!r} (clips: {', '.join(character.clips) or 'none'})")
    lighting = load_light_source(light, order=character.sh_order)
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
        document = json.loads(read_regular(source).decode("utf-8"))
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


class Routes:
    """URL paths to files: the page's, three.js's, artprt-three's and the character's."""

    def __init__(self, config, files, three, package):
        self.config, self.files, self.three, self.package = config, files, three, package

    def find(self, path):
        """``(bytes or a file, content type)`` for a decoded URL path, or None."""
        if path in ("/", "/index.html"):
            return WEB_ROOT / "index.html", TYPES[".html"]
        if path == "/config.json":
            return json.dumps(self.config).encode(), TYPES[".json"]
        parts = path[1:].split("/")
        if parts[0] == "asset" and len(parts) == 2 and parts[1] in self.files:
            target = self.files[parts[1]]
            return target, ASSET_TYPES.get(target.suffix.lower(), "application/octet-stream")
        if parts[0] == "three" and any(tuple(parts[1:1 + len(f)]) == f for f in THREE_FOLDERS):
            return _within(self.three, parts[1:])
        if parts[0] == "artprt-three" and (parts[1:] == ["package.json"] or (len(parts) == 3 and parts[1] == "src")):
            return _within(self.package, parts[1:])
        if len(parts) == 1:
            return _within(WEB_ROOT, parts)
        return None


def _clean(raw):
    """The decoded path of a request target, or None for anything odd: not absolute,
    control characters (a NUL among them), backslashes, empty, '.' or '..' segments."""
    path = unquote(urlsplit(raw).path, errors="strict") if len(raw) <= MAX_PATH else ""
    if not path.startswith("/") or "\\" in path or any(ord(c) < 32 or ord(c) == 127 for c in path):
        return None
    segments = path[1:].split("/")
    if path != "/" and any(s in ("", ".", "..") for s in segments):
        return None
    return path


def _within(root, parts):
    """The file ``parts`` names under ``root`` with a served suffix, or None."""
    target = root.joinpath(*parts).resolve()
    if target.suffix not in TYPES or not target.is_relative_to(root.resolve()) or not target.is_file():
        return None
    return target, TYPES[target.suffix]


def _printable(text, limit=200):
    """A request's text for a log line: one line, bounded."""
    text = text if isinstance(text, str) else repr(text)
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[:limit])


_LOG_LOCK = threading.Lock()


def _log(line):
    """One whole line on stderr: handler threads log at once, and ``print`` writes the
    text and its newline apart, so two lines could run into one."""
    try:
        with _LOG_LOCK:
            sys.stderr.write(f"artprt web: {line}\n")
            sys.stderr.flush()
    except (OSError, ValueError):  # stderr closed or gone: the server goes on
        pass


class _Handler(BaseHTTPRequestHandler):
    """GET and HEAD of the routes' files; each failure one log line."""

    timeout = 30  # seconds a silent client holds its thread
    server_version = "artprt-web"

    def __init__(self, *args, routes, **kwargs):
        self.routes = routes
        super().__init__(*args, **kwargs)

    def do_GET(self):  # noqa: N802 - the base class's name
        self._answer(head=False)

    def do_HEAD(self):  # noqa: N802
        self._answer(head=True)

    def _answer(self, head):
        try:
            path = _clean(self.path)
            found = self.routes.find(path) if path is not None else None
            if found is not None:
                content, kind = found
                body = content if isinstance(content, bytes) else read_regular(content, guarded=False)  # never a FIFO
        except (OSError, ValueError):  # a name the file system refuses, a file gone
            found = None
        if found is None:
            self.send_error(HTTPStatus.NOT_FOUND)
            return
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        # cross-origin isolated (everything is same-origin), so performance.now() has
        # microseconds for the frame times, not 0.1 ms
        self.send_header("Cross-Origin-Opener-Policy", "same-origin")
        self.send_header("Cross-Origin-Embedder-Policy", "require-corp")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def log_request(self, code="-", size="-"):
        pass  # quiet on success: the command prints its URL, not every request

    def log_error(self, format, *args):  # noqa: A002 - the base class's name
        client = f"{self.client_address[0]}:{self.client_address[1]}"
        _log(f"{client} '{_printable(self.requestline)}': {_printable(format % args)}")


class _Server(ThreadingHTTPServer):
    """Handler threads that never hold up the server's exit, and a reset client, a broken
    pipe or any other failure of one request as one log line."""

    daemon_threads = True
    block_on_close = False

    def handle_error(self, request, client_address):
        error = sys.exc_info()[1]
        _log(f"{client_address[0]}:{client_address[1]}: {type(error).__name__}: {_printable(str(error))}")


def make_server(source, asset, light="sky", clip=None, port=0):
    """A ThreadingHTTPServer on 127.0.0.1 (``port`` 0: any free port) serving the page for
    ``source`` and ``asset``; ``server.url`` is its address. Call ``serve_forever``."""
    config, files = page_config(source, asset, light, clip)
    try:
        routes = Routes(config, files, three_root(), package_root())
    except ThreeError as exc:
        raise WebError(str(exc)) from None
    try:
        server = _Server(("127.0.0.1", port), partial(_Handler, routes=routes))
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

    if sys.platform in ("darwin", "win32") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        try:
            webbrowser.get()
            return True
        except webbrowser.Error:
            return False
    return False
