"""REST routes (docs/rest.md): status and session control. Errors are {"error": {code, message}}."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request

from server.messages import (
    ConfirmBody,
    EstopBody,
    ScaleBody,
    SimResetBody,
    StateReply,
    Status,
    TelemetryReply,
)
from server.runtime import Runtime
from server.session import SessionError, TeleopState

router = APIRouter(prefix="/api")


def _runtime(request: Request) -> Runtime:
    runtime: Runtime = request.app.state.runtime
    return runtime


def _reply(runtime: Runtime, did: str) -> StateReply:
    """The state after a call; `did` says what this call did (status's `teleop.reason` says
    why the session is in its state, which an earlier call may have set)."""
    session = runtime.session
    return StateReply(state=session.state.value, scale=session.scale, reason=did)


def _unchanged(what: str, state: TeleopState) -> str:
    return f"{what}: nothing to do, the session is {state.value}"


@router.get(
    "/status",
    summary="Live state of robot, session, input, latency and recording",
    response_model=Status,
    response_model_exclude_unset=True,
)
def status(request: Request) -> Status:
    return _runtime(request).status_model()


@router.get(
    "/telemetry",
    summary="Percentiles of every pipeline stage and of the control loop",
    response_model=TelemetryReply,
)
def telemetry(
    request: Request,
    since_tick: Annotated[int | None, Query(ge=0)] = None,
    since_frame: Annotated[int | None, Query(ge=0)] = None,
) -> TelemetryReply:
    """`since_tick` / `since_frame`: only the samples after an earlier reply's
    `control.ticks` / `control.frames_commanded` (a benchmark's window)."""
    return TelemetryReply.model_validate(
        _runtime(request).telemetry.detail(since_tick, since_frame)
    )


@router.post("/teleop/engage", summary="Start following the operator's hands (re-anchors)")
def engage(request: Request) -> StateReply:
    runtime = _runtime(request)
    before = runtime.session.state
    runtime.session.engage()
    if before is TeleopState.ENGAGED:
        return _reply(runtime, "already engaged: the robot follows the operator")
    return _reply(runtime, "engaged: the robot follows the operator (re-anchored)")


@router.post("/teleop/pause", summary="Stop following; the robot holds")
def pause(request: Request) -> StateReply:
    runtime = _runtime(request)
    if runtime.session.pause("paused from the REST API") is TeleopState.PAUSED:
        return _reply(runtime, "paused: the robot holds")
    return _reply(runtime, _unchanged("pause", runtime.session.state))


@router.post("/teleop/scale", summary="Set the motion scale (e.g. 1.0 ↔ 0.3 for precision)")
def scale(request: Request, body: ScaleBody) -> StateReply:
    runtime = _runtime(request)
    scale = runtime.session.set_scale(body.scale)
    return _reply(runtime, f"scale set to {scale:g} (re-anchored)")


@router.post("/estop", summary="Emergency stop: the robot holds until /api/estop/clear")
def estop(request: Request, body: EstopBody | None = None) -> StateReply:
    runtime = _runtime(request)
    reason = (body or EstopBody()).reason
    runtime.session.estop(reason)
    return _reply(runtime, f"e-stopped ({reason}): clear it with POST /api/estop/clear")


@router.post("/estop/clear", summary="Leave the e-stop (to idle; engage again to move)")
def estop_clear(request: Request) -> StateReply:
    runtime = _runtime(request)
    if runtime.session.state is not TeleopState.ESTOPPED:
        return _reply(runtime, _unchanged("clear e-stop", runtime.session.state))
    runtime.session.clear_estop()
    return _reply(runtime, "e-stop cleared: engage to move")


@router.post(
    "/sim/reset",
    summary="Robot home, the task's objects at a seed's start (the next without one; pauses)",
)
def sim_reset(request: Request, body: SimResetBody | None = None) -> StateReply:
    runtime = _runtime(request)
    engaged = runtime.session.state is TeleopState.ENGAGED
    runtime.reset_sim((body or SimResetBody()).seed)
    paused = ", paused: engage to move" if engaged else ""
    return _reply(runtime, f"simulation reset: robot and objects are home{paused}")


def _confirmed(body: ConfirmBody | None, what: str) -> None:
    if body is None or not body.confirm:
        raise SessionError(
            "confirm_required",
            f"{what} moves or re-arms the robot: check its surroundings are clear, then send "
            '{"confirm": true}',
            400,
        )


@router.post("/robot/home", summary="Move to the home configuration (planned, slow; pauses)")
def robot_home(request: Request, body: ConfirmBody | None = None) -> StateReply:
    _confirmed(body, "home")
    runtime = _runtime(request)
    runtime.home()
    return _reply(runtime, "moving home: a planned joint motion (robot.homing in status)")


@router.post("/robot/recover", summary="Clear a robot fault after checking it (stays paused)")
def robot_recover(request: Request, body: ConfirmBody | None = None) -> StateReply:
    _confirmed(body, "recover")
    runtime = _runtime(request)
    return _reply(runtime, runtime.recover())
