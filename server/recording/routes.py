"""REST routes for recording (docs/recording.md): start/stop an episode, live state, episode list.

Every answer is a model of server/messages.py (`response_model`), so /openapi.json and the page's
generated types describe them.
"""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.messages import (
    EpisodeDetail,
    EpisodeList,
    RecordingDetail,
    RecordingStatus,
    RecordingStopped,
    StartBody,
    StopBody,
)
from server.recording.recorder import Recorder

__all__ = ["router"]

router = APIRouter(prefix="/api", tags=["recording"])


def _recorder(request: Request) -> Recorder:
    recorder: Recorder = request.app.state.runtime.recorder
    return recorder


@router.post(
    "/recording/start",
    summary="Start recording an episode (409 when one is running)",
    response_model=RecordingStatus,
)
def recording_start(request: Request, body: StartBody) -> RecordingStatus:
    recorder = _recorder(request)
    if body.seed is not None:  # the episode starts from that seed's start
        recorder.check_idle()
        request.app.state.runtime.reset_sim(body.seed)
    return RecordingStatus.model_validate(recorder.start(body.task, seed=body.seed))


@router.post(
    "/recording/stop",
    summary="Stop the episode: keep (commit) or discard it",
    response_model=RecordingStopped,
    response_model_exclude_unset=True,  # `commit_s` only when an episode was committed
)
def recording_stop(request: Request, body: StopBody | None = None) -> RecordingStopped:
    return RecordingStopped.model_validate(_recorder(request).stop(keep=(body or StopBody()).keep))


@router.get(
    "/recording",
    summary="Recording state: active, episode, frames, duration, dropped",
    response_model=RecordingDetail,
)
def recording_state(request: Request) -> RecordingDetail:
    return RecordingDetail.model_validate(_recorder(request).detail())


@router.get(
    "/episodes",
    summary="Episodes of the dataset: index, task, length, duration, cameras",
    response_model=EpisodeList,
)
def episodes(request: Request) -> EpisodeList:
    recorder = _recorder(request)
    dataset = recorder.dataset
    return EpisodeList.model_validate(
        {
            "dataset": str(recorder.root),
            "fps": recorder.fps,
            "episodes": recorder.episodes(),
            "dataset_error": dataset.mismatch if dataset is not None else None,
        }
    )


@router.get(
    "/episodes/{index}", summary="One episode (404 when unknown)", response_model=EpisodeDetail
)
def episode(request: Request, index: int) -> EpisodeDetail:
    return EpisodeDetail.model_validate(_recorder(request).episode(index))
