"""``/api/viewer/``: the Rerun web viewer that ships in the rerun wheel, served from our origin so
that it opens ``/api/artifacts/...`` recordings without CORS (``?url=<origin>/api/artifacts/x.rrd``).

The files come from :func:`lbw.record.viewer.viewer_assets` (extracted once per rerun version).
Its page is served as :func:`lbw.record.viewer.quiet_index` rewrites it (no font servers, its
usage analytics answered in the page, no release check), and a Content Security Policy keeps
any other request on our origin, so the page works offline and talks to nobody else.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse

from backend.errors import ExecutorError, NotFound

router = APIRouter(prefix="/viewer", tags=["viewer"])

OFFLINE_CSP = "connect-src 'self' blob: data:; font-src 'self' data:; img-src 'self' blob: data:"
"""Fetches, fonts and images from our origin only; scripts and wasm as the viewer ships them."""
MEDIA_TYPES = {".js": "text/javascript", ".wasm": "application/wasm", ".ico": "image/x-icon"}


@lru_cache(maxsize=1)
def _assets() -> Path:
    from lbw.record.viewer import ViewerError, viewer_assets

    try:
        return viewer_assets()
    except ViewerError as exc:  # no rerun wheel, or its files cannot be extracted
        raise ExecutorError(f"the Rerun web viewer is unavailable: {exc}") from exc


@router.get("", include_in_schema=False)
def viewer_root() -> RedirectResponse:
    return RedirectResponse("/api/viewer/")


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def viewer_index() -> HTMLResponse:
    """The viewer; ``?url=`` names the recording (``&renderer=webgl`` without a GPU)."""
    from lbw.record.viewer import quiet_index

    html = (_assets() / "index.html").read_text(encoding="utf-8")
    headers = {"Cache-Control": "no-cache", "Content-Security-Policy": OFFLINE_CSP}
    return HTMLResponse(quiet_index(html), headers=headers)


@router.get("/{name}", include_in_schema=False)
def viewer_file(name: str) -> FileResponse:
    from lbw.record.viewer import OPTIONAL_FILES, VIEWER_FILES

    if name not in VIEWER_FILES + OPTIONAL_FILES or name == "index.html":
        raise NotFound("viewer file", name)
    path = _assets() / name
    if not path.is_file():
        raise NotFound("viewer file", name)
    return FileResponse(path, media_type=MEDIA_TYPES.get(path.suffix), headers={"Cache-Control": "no-cache"})
