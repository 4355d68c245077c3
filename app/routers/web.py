"""``GET /`` and ``GET /static/...``: the web front end (plain HTML/CSS/JS modules).

Everything the page needs ships in ``app/static`` (three.js is vendored under
``static/vendor``), so it works without internet access. The page talks to the
``/v1`` API only; this router just serves files.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.errors import ApiError

router = APIRouter(tags=["web"])
STATIC_DIR = Path(__file__).resolve().parent.parent / "static"

#: explicit types: the platform's mimetypes table may lack .mjs or map .js oddly
MEDIA_TYPES: dict[str, str] = {
    ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml", ".png": "image/png", ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8", ".json": "application/json",
}
#: vendored files are pinned by version; the app's own files change with a release
VENDOR_CACHE = "public, max-age=86400"
APP_CACHE = "no-cache"


@router.api_route("/", methods=["GET", "HEAD"], include_in_schema=False)
def index() -> FileResponse:
    return FileResponse(STATIC_DIR / "index.html", media_type=MEDIA_TYPES[".html"],
                        headers={"Cache-Control": APP_CACHE})


@router.api_route("/static/{path:path}", methods=["GET", "HEAD"], include_in_schema=False,
                 name="static")
def static_file(path: str) -> FileResponse:
    """One file under ``app/static`` (404 ``not_found`` outside it or for unknown types)."""
    target = (STATIC_DIR / path).resolve()
    media_type = MEDIA_TYPES.get(target.suffix.lower())
    if (not target.is_relative_to(STATIC_DIR) or not target.is_file()
            or media_type is None):
        raise ApiError(404, "not_found", f"No static file {path!r}.")
    cache = VENDOR_CACHE if target.is_relative_to(STATIC_DIR / "vendor") else APP_CACHE
    return FileResponse(target, media_type=media_type, headers={"Cache-Control": cache})
