"""`GET /api/scene` (how to read the twin) and `GET /api/scene.glb` (its geometry)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

router = APIRouter()


def _twin(request: Request) -> Any:
    return getattr(request.app.state, "twin", None)


@router.get("/api/scene", summary="The twin's bodies, arms and pose-message layout")
async def scene(request: Request) -> JSONResponse:
    twin = _twin(request)
    if twin is None:
        return _unavailable("the twin is not running")
    return JSONResponse(twin.describe())


@router.get("/api/scene.glb", summary="The running setup's visual geometry (glTF binary)")
async def scene_glb(request: Request) -> Response:
    twin = _twin(request)
    if twin is None:
        return _unavailable("the twin is not running")
    gzipped = "gzip" in request.headers.get("accept-encoding", "")
    try:
        glb = await twin.glb(gzipped=gzipped)
    except Exception as exc:
        return _unavailable(f"the scene could not be built: {type(exc).__name__}: {exc}")
    etag = f'"{twin.info.digest[:16]}"'
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers={"ETag": etag})
    return Response(
        glb,
        media_type="model/gltf-binary",
        headers={
            "ETag": etag,
            "Cache-Control": "no-cache",
            "Vary": "Accept-Encoding",
            **({"Content-Encoding": "gzip"} if gzipped else {}),
        },
    )


def _unavailable(message: str) -> JSONResponse:
    return JSONResponse(
        {"error": {"code": "twin_unavailable", "message": message}}, status_code=503
    )
