"""The dashboard page (it holds no data: it asks the API with the token from its URL's #fragment)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, RedirectResponse

STATIC = Path(__file__).resolve().parents[1] / "static"
# The dashboard loads its script and style from here and talks only to this server.
CONTENT_SECURITY_POLICY = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                           "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")

router = APIRouter(include_in_schema=False)


@router.get("/")
async def root():
    return RedirectResponse("/dashboard")


@router.get("/dashboard")
async def dashboard():
    return FileResponse(STATIC / "dashboard.html", headers={"Cache-Control": "no-store",
                                                             "Content-Security-Policy": CONTENT_SECURITY_POLICY,
                                                             "X-Content-Type-Options": "nosniff"})
