"""REST routes for recording (PROTOCOL.md): start/stop an episode, live state, episode list."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from server.messages import StartBody, StopBody
from server.recording.recorder import Recorder

router = APIRouter(prefix="/api", tags=["recording"])


def _recorder(request: Request) -> Recorder:
    recorder: Recorder = request.app.state.runtime.recorder
    return recorder


@router.post("/recording/start", summary="Start recording an episode (409 when one is running)")
def recording_start(request: Request, body: StartBody) -> dict[str, Any]:
    return _recorder(request).start(body.task)


@router.post("/recording/stop", summary="Stop the episode: keep (commit) or discard it")
def recording_stop(request: Request, body: StopBody | None = None) -> dict[str, Any]:
    return _recorder(request).stop(keep=(body or StopBody()).keep)


@router.get("/recording", summary="Recording state: active, episode, frames, duration, dropped")
def recording_state(request: Request) -> dict[str, Any]:
    return _recorder(request).detail()


@router.get("/episodes", summary="Episodes of the dataset: index, task, length, duration, cameras")
def episodes(request: Request) -> dict[str, Any]:
    recorder = _recorder(request)
    dataset = recorder.dataset
    return {
        "dataset": str(recorder.root),
        "fps": recorder.fps,
        "episodes": recorder.episodes(),
        "dataset_error": dataset.mismatch if dataset is not None else None,
    }


@router.get("/episodes/{index}", summary="One episode (404 when unknown)")
def episode(request: Request, index: int) -> dict[str, Any]:
    return _recorder(request).episode(index)
