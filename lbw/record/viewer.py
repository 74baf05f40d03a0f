"""The Rerun viewer for recordings: the native viewer where there is a display, otherwise the web
viewer that ships inside the rerun wheel, served by us on loopback beside the recording.

The web viewer is three static files (:data:`VIEWER_FILES`). Some wheels ship them as
``rerun/web_viewer.zip``; the Linux wheels embed them in the ``rerun`` executable instead, whose
own web server binds every interface by default. :func:`viewer_assets` gets them once per rerun
version, from the zip or from that server started with ``--bind 127.0.0.1`` for the few seconds
it takes, and keeps them in a cache folder. :class:`RecordingServer` serves those files and
``.rrd`` files from one origin (no CORS), so the viewer opens ``/?url=<origin>/recordings/<name>``;
the dashboard's backend serves the same folder beside its own recordings.

Nothing here imports the rerun SDK: only the installed wheel's files are used.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import logging
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
import zipfile
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

log = logging.getLogger(__name__)

VIEWER_FILES = ("index.html", "re_viewer.js", "re_viewer_bg.wasm")
OPTIONAL_FILES = ("favicon.ico", "sw.js")  # served when the wheel has them
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript",
    ".wasm": "application/wasm",
    ".ico": "image/x-icon",
    ".rrd": "application/octet-stream",
}
LOOPBACK = "127.0.0.1"
RECORDINGS_PREFIX = "/recordings/"


class ViewerError(RuntimeError):
    """The viewer cannot be found, extracted or started."""


@dataclass(frozen=True)
class ViewerConfig:
    start_timeout: float = 60.0  # [s] for the embedded web server to answer during extraction
    chunk: int = 1 << 20  # [bytes] per write when serving a file


def rerun_version() -> str:
    """The installed rerun-sdk version, e.g. ``0.41.0``."""
    try:
        return importlib.metadata.version("rerun-sdk")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ViewerError("rerun-sdk is not installed (pip install rerun-sdk)") from exc


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise ViewerError(f"the {name!r} package of rerun-sdk is missing")
    return Path(list(spec.submodule_search_locations)[0])


def rerun_cli() -> Path:
    """The ``rerun`` executable inside the wheel (viewer, ``rrd verify``, ``rrd print``)."""
    folder = _package_dir("rerun_cli")
    suffix = ".exe" if sys.platform.startswith("win") else ""
    candidates = [folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun"] if sys.platform == "darwin" else []
    candidates.append(folder / f"rerun{suffix}")
    for path in candidates:
        if path.is_file():
            return path
    raise ViewerError(f"no rerun executable in {folder}")


def default_cache() -> Path:
    """``$XDG_CACHE_HOME/lbw`` (``~/.cache/lbw``): third-party files, not artifacts."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lbw"


def viewer_assets(cache: Path | None = None, config: ViewerConfig | None = None) -> Path:
    """The folder holding the web viewer's :data:`VIEWER_FILES` for the installed rerun version
    (extracted on first use, then reused)."""
    folder = (cache or default_cache()) / f"rerun-web-{rerun_version()}"
    if all((folder / name).is_file() for name in VIEWER_FILES):
        return folder
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        archive = _package_dir("rerun") / "web_viewer.zip"
        if archive.is_file():
            _extract_zip(archive, tmp)
        else:
            _download_from_cli(tmp, config or ViewerConfig())
        missing = [name for name in VIEWER_FILES if not (tmp / name).is_file()]
        if missing:
            raise ViewerError(f"the rerun {rerun_version()} web viewer lacks {', '.join(missing)}")
        shutil.rmtree(folder, ignore_errors=True)
        tmp.rename(folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    log.info("web viewer files in %s", folder)
    return folder


def _extract_zip(archive: Path, dest: Path) -> None:
    with zipfile.ZipFile(archive) as z:
        for info in z.infolist():
            name = Path(info.filename).name
            if name in VIEWER_FILES + OPTIONAL_FILES:
                (dest / name).write_bytes(z.read(info))


def free_port(host: str = LOOPBACK) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _download_from_cli(dest: Path, config: ViewerConfig) -> None:
    """Copy the viewer files out of the ``rerun`` executable's web server (loopback only)."""
    web, grpc = free_port(), free_port()
    cmd = [str(rerun_cli()), "--serve-web", "--bind", LOOPBACK, "--web-viewer-port", str(web)]
    cmd += ["--port", str(grpc)]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        base = f"http://{LOOPBACK}:{web}/"
        _wait_for(base, proc, config.start_timeout)
        for name in VIEWER_FILES + OPTIONAL_FILES:
            try:
                with urllib.request.urlopen(base + name, timeout=config.start_timeout) as r:
                    (dest / name).write_bytes(r.read())
            except urllib.error.HTTPError:
                if name in VIEWER_FILES:
                    raise
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _wait_for(url: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            raise ViewerError(f"the rerun web server exited ({proc.returncode}): {err.strip()[-500:]}")
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            time.sleep(0.2)
    raise ViewerError(f"the rerun web server did not answer at {url} within {timeout:.0f} s")


def viewer_url(base: str, recording_url: str, renderer: str | None = None) -> str:
    """The web viewer at ``base`` opening ``recording_url`` (``renderer``: webgl | webgpu)."""
    query = {"url": recording_url} | ({"renderer": renderer} if renderer else {})
    return f"{base.rstrip('/')}/?{urllib.parse.urlencode(query)}"


VIEWER_TELEMETRY_HOSTS = ("tel.rerun.io",)
"""Where the Rerun web viewer sends usage analytics (rerun 0.41: a POST per viewer start, data
source and recording opened)."""
VIEWER_OPTIONS = "check_for_updates_on_startup: false, analytics: false,"
"""Added to the viewer's start options: no release check on api.github.com; ``analytics`` is the
switch of later viewers (0.41 ignores it, hence :data:`VIEWER_FETCH_GUARD`)."""
VIEWER_FETCH_GUARD = """<script>
  // LbW Lab: the viewer's usage analytics are answered here, never sent (rerun 0.41's web viewer
  // has no option to turn them off; the page's Content Security Policy would refuse them, noisily).
  (() => {
    const telemetry = new Set(TELEMETRY_HOSTS), send = window.fetch.bind(window);
    window.fetch = (what, init) => {
      const url = new URL(what instanceof Request ? what.url : String(what), location.href);
      if (!telemetry.has(url.hostname)) return send(what, init);
      return Promise.resolve(new Response(null, { status: 204 }));
    };
  })();
</script>
""".replace("TELEMETRY_HOSTS", json.dumps(list(VIEWER_TELEMETRY_HOSTS)))
_FONT_LINKS = re.compile(r"<link[^>]*https://fonts\.(?:googleapis|gstatic)\.com[^>]*>\s*", re.S)
_VIEWER_OPTIONS_AT = re.compile(r"(const options = \{)")
_FIRST_SCRIPT = re.compile(r"<script\b")


def quiet_index(html: str) -> str:
    """The viewer's page as we serve it (``lbw view``, the service's ``/api/viewer/``): offline
    (no links to font servers) and quiet (telemetry answered in the page, no release check):
    the guard goes before the viewer's first script, the options into the object the page
    starts the viewer with. A page without them is returned without them."""
    html = _FONT_LINKS.sub("", html)
    html = _VIEWER_OPTIONS_AT.sub(lambda m: f"{m[1]} {VIEWER_OPTIONS}", html, count=1)
    at = _FIRST_SCRIPT.search(html)
    return html if at is None else html[: at.start()] + VIEWER_FETCH_GUARD + html[at.start() :]


class RecordingServer:
    """The web viewer and ``.rrd`` files from one origin, bound to ``host`` (loopback unless
    asked otherwise). ``recordings`` maps served names to files; a recording is at
    ``/recordings/<name>``. Runs in a daemon thread after :meth:`start`."""

    def __init__(
        self,
        recordings: dict[str, Path],
        port: int = 0,
        host: str = LOOPBACK,
        assets: Path | None = None,
        config: ViewerConfig | None = None,
    ):
        self.config = config or ViewerConfig()
        self.assets = assets or viewer_assets(config=self.config)
        routes = {
            f"/{n}": self.assets / n for n in VIEWER_FILES + OPTIONAL_FILES if (self.assets / n).is_file()
        }
        routes |= {RECORDINGS_PREFIX + urllib.parse.quote(n): Path(p) for n, p in recordings.items()}
        index = quiet_index((self.assets / "index.html").read_text(encoding="utf-8")).encode("utf-8")
        self.names = list(recordings)
        attrs = {"routes": routes, "pages": {"/": index}, "chunk": self.config.chunk}
        handler = type("Handler", (_Handler,), attrs)
        try:
            self.httpd = ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            raise ViewerError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def origin(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host!s}:{port}"

    def url(self, name: str | None = None, renderer: str | None = None) -> str:
        """The viewer URL that opens recording ``name`` (default: the first)."""
        name = name or self.names[0]
        return viewer_url(self.origin, self.origin + RECORDINGS_PREFIX + urllib.parse.quote(name), renderer)

    def start(self) -> RecordingServer:
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="lbw-viewer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def __enter__(self) -> RecordingServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class _Handler(BaseHTTPRequestHandler):
    routes: dict[str, Path] = {}
    pages: dict[str, bytes] = {}  # answered from memory (the viewer's page, rewritten)
    chunk = 1 << 20

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (the base's name)
        log.debug("%s %s", self.address_string(), format % args)

    def _file(self) -> Path | None:
        path = urllib.parse.urlsplit(self.path).path
        file = self.routes.get(path)
        if file is None or not file.is_file():
            self.send_error(HTTPStatus.NOT_FOUND)
            return None
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", CONTENT_TYPES.get(file.suffix, "application/octet-stream"))
        self.send_header("Content-Length", str(file.stat().st_size))
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        return file

    def _page(self) -> bytes | None:
        page = self.pages.get(urllib.parse.urlsplit(self.path).path)
        if page is not None:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", CONTENT_TYPES[".html"])
            self.send_header("Content-Length", str(len(page)))
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
        return page

    def do_HEAD(self) -> None:  # noqa: N802 (http.server's naming)
        if self._page() is None:
            self._file()

    def do_GET(self) -> None:  # noqa: N802
        if (page := self._page()) is not None:
            self.wfile.write(page)
            return
        file = self._file()
        if file is None:
            return
        with file.open("rb") as f:
            try:
                while block := f.read(self.chunk):
                    self.wfile.write(block)
            except (BrokenPipeError, ConnectionResetError):
                pass


def has_display() -> bool:
    """Whether a native window can open (macOS and Windows always; elsewhere X11 or Wayland)."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_native(path: Path) -> int:
    """Open ``path`` in the native viewer and wait for it to close; returns its exit code."""
    return subprocess.call([str(rerun_cli()), str(path)])
