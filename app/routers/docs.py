"""``GET /docs`` (Swagger UI) and ``GET /redoc`` (ReDoc) from files the app ships.

FastAPI's own pages load both from a CDN and are blank offline; these are the same
pages pointed at ``app/static/vendor/{swagger-ui,redoc}`` (versions and checksums in
each folder's PROVENANCE.txt), with nothing else fetched from outside: no validator
badge, no web fonts, and a Content-Security-Policy that keeps the pages to this server
(ReDoc's footer would load its logo from cdn.redoc.ly).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse

router = APIRouter(tags=["docs"])

#: same origin only; inline script/style are the pages' own bootstrap, blob: ReDoc's worker
DOCS_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' blob:; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data:; font-src 'self' data:; "
            "worker-src 'self' blob:; connect-src 'self'")

_VENDOR = "/static/vendor"
#: swagger-ui's defaults, minus the badge it would fetch from validator.swagger.io
SWAGGER_PARAMETERS = {"validatorUrl": None, "deepLinking": True, "tryItOutEnabled": False,
                      "displayRequestDuration": True}


@router.get("/docs", include_in_schema=False)
def swagger_ui(request: Request) -> HTMLResponse:
    return _offline(get_swagger_ui_html(
        openapi_url=str(request.app.openapi_url), title=f"{request.app.title} — API",
        swagger_js_url=f"{_VENDOR}/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url=f"{_VENDOR}/swagger-ui/swagger-ui.css",
        swagger_favicon_url="/static/favicon.svg", swagger_ui_parameters=SWAGGER_PARAMETERS))


@router.get("/redoc", include_in_schema=False)
def redoc(request: Request) -> HTMLResponse:
    return _offline(get_redoc_html(
        openapi_url=str(request.app.openapi_url), title=f"{request.app.title} — API",
        redoc_js_url=f"{_VENDOR}/redoc/redoc.standalone.js",
        redoc_favicon_url="/static/favicon.svg", with_google_fonts=False))


def _offline(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = DOCS_CSP
    return page
