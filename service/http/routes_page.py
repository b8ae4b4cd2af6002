"""The operator's page: ``GET /`` is the page, ``GET /ui/{name}`` its assets (``page/``).

The page is a client of the public API like any other (it signs in with the service's tokens
and reads the same routes), so serving it grants nothing: the shell and its scripts hold no
data and are public. The files ship inside the package (no build step, no third-party code)
and are read once, at the first request. Every answer carries a Content-Security-Policy that
lets the page talk to this service only: no other host, no inline script, no framing.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import Response
from slipkb.service.http.problems import ProblemError

router = APIRouter(tags=["page"])

#: What the page may load and where it may connect: this service only.
CONTENT_SECURITY_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # The assets change with the package; revalidating costs little on a page kept open.
    "Cache-Control": "no-cache",
}
MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
}
#: An asset's name: a plain file name of the page folder, no path.
ASSET_PATTERN = r"^[a-z][a-z0-9_-]{0,63}\.(html|js|css|svg)$"


@cache
def assets() -> dict[str, tuple[bytes, str]]:
    """name -> (content, media type) of every file of the page folder."""
    folder = resources.files("slipkb.service.http") / "page"
    found: dict[str, tuple[bytes, str]] = {}
    for entry in folder.iterdir():
        media = MEDIA_TYPES.get("." + entry.name.rpartition(".")[2])
        if entry.is_file() and media is not None:
            found[entry.name] = (entry.read_bytes(), media)
    return found


def _answer(name: str) -> Response:
    asset = assets().get(name)
    if asset is None:
        raise ProblemError(
            404, "not-found", "Not found",
            f"the page has no file {name!r}; it has {', '.join(sorted(assets())) or 'none'}",
        )
    content, media = asset
    return Response(content, media_type=media, headers=HEADERS)


@router.get("/", summary="The operator's page (fleet, robots, knowledge base)",
            response_class=Response, include_in_schema=False)
async def page() -> Response:
    return _answer("index.html")


@router.get("/ui/{name}", summary="A file of the operator's page", response_class=Response,
            include_in_schema=False)
async def asset(
    name: Annotated[str, Path(pattern=ASSET_PATTERN, description="a file of the page")],
) -> Response:
    return _answer(name)
