"""The Rerun web viewer's files, served by this service (same origin as the dashboard, under its
Content-Security-Policy): the ``rerun-notebook`` package of the SDK's own version ships them
(``widget.js``, ``widget.css``, ``re_viewer_bg.wasm``). The path carries the version, so the
files are cached for good and a new SDK never meets an old viewer."""

from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

import rerun as rr
from fastapi import FastAPI
from fastapi.responses import FileResponse, JSONResponse, Response

#: the viewer's files and their media types (nothing else under the path is served)
FILES = {
    "widget.js": "text/javascript",
    "widget.css": "text/css",
    "re_viewer_bg.wasm": "application/wasm",
}
#: the frame the dashboard runs the viewer in (this package's own files, ``viewer_frame/``)
FRAME_FILES = {
    "frame.html": "text/html; charset=utf-8",
    "frame.js": "text/javascript",
}
FRAME_DIR = Path(__file__).parent / "viewer_frame"
VIEWER_PATH = f"/viewer/rerun-{rr.__version__}"

#: The frame's policy. The dashboard embeds it in an iframe sandboxed to scripts alone (an
#: opaque origin: no cookies, no storage, nothing of the dashboard), which Chromium runs in a
#: renderer process of its own, so the viewer's start never holds the page. The header sandboxes
#: it the same way if it is opened by itself; only this service's pages may embed it. It loads
#: the viewer's files from here and connects nowhere: the recording comes from the page.
FRAME_CSP = (
    "default-src 'none'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src data: blob:; font-src data:; connect-src 'self'; worker-src blob:; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'self'; sandbox allow-scripts"
)
#: the frame is an opaque origin: its module scripts and the viewer's WebAssembly are fetched
#: with CORS (Origin: null). These files are the same for everyone and hold no patient data.
_SHARED = {"Access-Control-Allow-Origin": "*", "X-Content-Type-Options": "nosniff"}


def static_dir() -> Path | None:
    """Where the installed rerun-notebook keeps the viewer (found without importing it: its
    ``__init__`` starts Jupyter machinery the service has no use for)."""
    spec = importlib.util.find_spec("rerun_notebook")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))) / "static"


def check_versions() -> str | None:
    """Why the viewer cannot be served, or None: it must be the SDK's own version."""
    try:
        have = importlib.metadata.version("rerun-notebook")
    except importlib.metadata.PackageNotFoundError:
        return "rerun-notebook is not installed"
    if have != rr.__version__:
        return f"rerun-notebook {have} does not match rerun-sdk {rr.__version__}"
    folder = static_dir()
    if folder is None or not all((folder / name).is_file() for name in FILES):
        return "rerun-notebook's viewer files are missing"
    return None


def install(app: FastAPI) -> None:
    """``GET /viewer/rerun-<version>/<file>`` for the three files, immutable."""
    folder = static_dir()
    problem = check_versions()
    # what the health check reports, found once (a look-up of the installed packages' metadata
    # costs more than the rest of a health check)
    app.state.viewer_url = VIEWER_PATH if problem is None else None

    @app.api_route(
        f"{VIEWER_PATH}/{{name}}",
        methods=["GET", "HEAD"],
        include_in_schema=False,
        response_model=None,
    )
    def viewer_file(name: str) -> Response:
        if problem is not None or folder is None:
            return JSONResponse(status_code=503, content={"detail": problem})
        frame = FRAME_FILES.get(name)
        if frame is not None:  # this service's own, changed with it: revalidated (its ETag)
            headers = {"Cache-Control": "no-cache", **_SHARED}
            if name == "frame.html":
                headers |= {"Content-Security-Policy": FRAME_CSP, "Referrer-Policy": "no-referrer"}
            return FileResponse(FRAME_DIR / name, media_type=frame, headers=headers)
        media = FILES.get(name)
        if media is None:
            return JSONResponse(status_code=404, content={"detail": "no such viewer file"})
        return FileResponse(
            folder / name,
            media_type=media,
            headers={"Cache-Control": "public, max-age=31536000, immutable", **_SHARED},
        )
