"""The viser dashboard: served through /dashboard/ with the token, draws robot and hands, its
controls drive the session; a foreign Origin, a missing token or viser's own port get nothing.

The screenshot test runs the whole app in this process (uvicorn in a thread, the real lifespan and
/ws) so it can hide scene layers and compare shots. With CI=true a missing Chromium is a failure.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from server.config import Settings
from server.dashboard.dashboard import task_text
from server.messages import TaskStatus
from server.runtime import Runtime
from server.session import TeleopState
from tests.tools.dashboard_tab import HeadlessTab, missing
from tests.tools.launch import REPO, free_port, start_server

ARTIFACTS = REPO / "artifacts" / "dashboard"
VIEW_W, VIEW_H = 1024, 700
SCENE_X = 600  # left of the GUI panel: only the 3-D view
# Warnings viser 1.1's own bundle prints at every load (not ours to fix), matched by prefix.
VISER_OWN_WARNINGS = ("warning: THREE.Clock: This module has been deprecated",)


def _need_browser() -> None:
    why = missing()
    if why is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"dashboard browser test {why}; CI=true, so this is a failure")
    pytest.skip(f"dashboard browser test {why}")


def test_serve_serves_the_dashboard_behind_the_token(tmp_path: Path) -> None:
    server = start_server(tmp_path, dashboard=True)
    try:
        info = server.status()["dashboard"]
        assert info is not None and info["url"].endswith("/dashboard/")
        assert "port" not in info and server.token not in str(info)  # status is open: no secret
        assert server.get("/dashboard/").status_code == 401
        with httpx.Client(base_url=server.base_url, timeout=10) as client:
            login = client.get(f"/dashboard/?token={server.token}")
            assert login.status_code == 303 and login.headers["location"] == "/dashboard/"
            cookie = login.headers["set-cookie"].lower()
            assert "httponly" in cookie and "samesite=strict" in cookie
            assert server.token not in cookie  # a derived value: it opens the dashboard only
            page = client.get("/dashboard/")
            assert page.status_code == 200 and "<html" in page.text.lower()
        assert f"/dashboard/?token={server.token}" in server.log()  # printed for the operator
    finally:
        server.stop()


def test_no_dashboard_flag_turns_it_off(tmp_path: Path) -> None:
    server = start_server(tmp_path)  # passes --no-dashboard
    try:
        assert server.status()["dashboard"] is None
    finally:
        server.stop()


# -- in-process app ------------------------------------------------------------------------------------
class _App:
    def __init__(self, tmp: Path) -> None:
        import uvicorn

        from server.app import create_app

        self.port = free_port()
        settings = Settings(
            http=True,
            host="127.0.0.1",
            port=self.port,
            dashboard_port=0,
            dataset=tmp / "data",
            cameras="none",
        )
        self.app = create_app(settings)
        self.token: str = self.app.state.token
        self.runtime: Runtime = self.app.state.runtime
        config = uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on"
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn-test", daemon=True)

    def __enter__(self) -> _App:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            assert time.monotonic() < deadline, "app did not start"
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_App]:
    with _App(Path(tmp_path_factory.mktemp("dash"))) as running:
        yield running


def _changed_pixels(a: Path, b: Path) -> int:
    from PIL import Image

    x = np.asarray(Image.open(a).convert("RGB"), dtype=np.int16)[:, :SCENE_X]
    y = np.asarray(Image.open(b).convert("RGB"), dtype=np.int16)[:, :SCENE_X]
    return int(np.count_nonzero(np.abs(x - y).max(axis=2) > 24))


def _settled_shot(tab: HeadlessTab, path: Path, tries: int = 15) -> Path:
    """Shoot until two shots in a row agree (the scene fades in; SwiftShader is slow)."""
    prev = path.with_suffix(".prev.png")
    tab.shot(prev)
    for _ in range(tries):
        tab.wait(600)
        tab.shot(path)
        if _changed_pixels(prev, path) < 50:
            break
        path.replace(prev)
    prev.unlink(missing_ok=True)
    return path


def test_screenshot_shows_robot_and_hands_after_teleop(app: _App) -> None:
    _need_browser()
    from tests.tools.client import HandStreamer

    dash = app.runtime.dashboard
    assert dash is not None
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    streamer = HandStreamer(f"ws://127.0.0.1:{app.port}/ws?token={app.token}", rate_hz=60.0)
    streamer.left_wrist = np.array([-0.2, 1.2, -0.35])
    with streamer:
        deadline = time.monotonic() + 10
        auth = {"Authorization": f"Bearer {app.token}"}
        while httpx.post(app.base + "/api/teleop/engage", headers=auth).status_code != 200:
            assert time.monotonic() < deadline, "could not engage"
            time.sleep(0.1)
        streamer.move_right((0.05, 0.05, -0.05), 1.0)
        time.sleep(0.5)
        assert app.runtime.control.snapshot().targets, "the control loop never set a target"
        with HeadlessTab(f"{dash.url}?token={app.token}", width=VIEW_W, height=VIEW_H) as tab:
            # "ready" is the canvas; viser's socket opens just after it.
            deadline = time.monotonic() + 10
            while dash.clients() != 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert dash.clients() == 1 and len(dash.admitted) == 1
            full = _settled_shot(tab, ARTIFACTS / "dashboard.png")
            dash.set_layer_visible("robot", False)
            no_robot = _settled_shot(tab, ARTIFACTS / "dashboard_no_robot.png")
            dash.set_layer_visible("robot", True)
            dash.set_layer_visible("hands", False)
            no_hands = _settled_shot(tab, ARTIFACTS / "dashboard_no_hands.png")
            dash.set_layer_visible("hands", True)
    robot_px = _changed_pixels(full, no_robot)
    hand_px = _changed_pixels(full, no_hands)
    (ARTIFACTS / "pixels.txt").write_text(f"robot {robot_px}\nhands {hand_px}\n")
    assert robot_px > 3000, f"robot barely drawn: {robot_px} pixels differ"
    assert hand_px > 150, f"hands barely drawn: {hand_px} pixels differ"


def test_gui_callbacks_drive_the_session_and_recording(app: _App) -> None:
    rt = app.runtime
    dash = rt.dashboard
    assert dash is not None
    cb = dash.callbacks
    from tests.tools.client import HandStreamer

    rt.session.pause("test")
    # Engage needs a live operator: one streaming over the socket while the session engages.
    with HandStreamer(f"ws://127.0.0.1:{app.port}/ws?token={app.token}", rate_hz=60.0):
        deadline = time.monotonic() + 10
        while not rt.session.snapshot()["operator_connected"] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)
        cb["engage"]()
        assert rt.session.state is TeleopState.ENGAGED, dash.message
    cb["pause"]()
    assert rt.session.state is TeleopState.PAUSED
    dash._gui["scale"].value = 0.5
    cb["scale"]()
    assert rt.session.scale == pytest.approx(0.5)
    cb["estop"]()
    assert rt.session.state is TeleopState.ESTOPPED
    cb["engage"]()  # refused while e-stopped, with a message, no exception
    assert rt.session.state is TeleopState.ESTOPPED and "e-stop" in dash.message
    cb["clear_estop"]()
    assert rt.session.state is TeleopState.IDLE
    cb["reset_sim"]()

    if getattr(rt, "recorder", None) is None:
        cb["record"]()
        assert "not available" in dash.message
        return
    dash._gui["task"].value = "pick the cube"
    cb["record"]()
    assert rt.recorder.active, dash.message
    time.sleep(0.3)
    cb["stop_keep"]()
    assert not rt.recorder.active, dash.message
    episodes = rt.recorder.episodes()
    assert episodes and episodes[-1]["task"] == "pick the cube"
    cb["record"]()
    assert rt.recorder.active
    cb["stop_discard"]()
    assert not rt.recorder.active and len(rt.recorder.episodes()) == len(episodes)
    dash._update_episodes()
    assert "pick the cube" in dash._gui["episodes"].content
    # panda's task ("put the cube in the bowl") was not solved: the kept episode says so, and
    # the status panel shows it waiting (nobody drives: the session is idle).
    assert episodes[-1]["success"] is False
    assert "| pick the cube | 0." in dash._gui["episodes"].content
    assert dash._gui["episodes"].content.rstrip().endswith("| no |")
    dash._update_panels()
    assert (
        "**Task** put the cube in the bowl — waiting: nobody drives (teleop idle)"
        in dash._gui["status"].content
    )


def test_task_progress_shows_only_while_someone_drives() -> None:
    task = TaskStatus(
        name="panda/cube_in_bowl",
        language="put the cube in the bowl",
        episode=0,
        step=412,
        success=False,
        success_step=-1,
        objects={},
    )
    assert task_text(task, "engaged") == "in progress (step 412)"
    for state in ("idle", "paused", "estopped"):  # the step counter climbs; nobody attempts it
        assert task_text(task, state) == f"waiting: nobody drives (teleop {state})"
    solved = task.model_copy(update={"success": True, "success_step": 300})
    assert task_text(solved, "idle") == task_text(solved, "engaged") == "**SUCCESS** at step 300"


def test_plots_read_seconds_before_now(app: _App) -> None:
    dash = app.runtime.dashboard
    assert dash is not None
    deadline = time.monotonic() + 10
    while len(dash._plot_t) < 3:  # 2 points/s
        assert time.monotonic() < deadline, "no plot points"
        time.sleep(0.1)
    for name in ("plot_rate", "plot_latency", "plot_ik"):
        plot = dash._gui[name]
        assert plot.scales["x"]["time"] is False  # uPlot's default reads the x values as dates
        assert tuple(plot.scales["x"]["range"]) == (-30.0, 0.0)
        t = np.asarray(plot.data[0])
        assert t[-1] == 0.0 and -30.0 <= t.min() < 0.0 and np.all(np.diff(t) > 0)


def test_a_rest_scale_change_moves_the_slider_without_a_warning(
    app: _App, caplog: pytest.LogCaptureFixture
) -> None:
    dash = app.runtime.dashboard
    assert dash is not None and dash.clients() == 0  # no dashboard open
    auth = {"Authorization": f"Bearer {app.token}"}
    before = app.runtime.session.scale
    try:
        with caplog.at_level(logging.WARNING, logger="server.dashboard"):
            r = httpx.post(app.base + "/api/teleop/scale", json={"scale": 0.45}, headers=auth)
            assert r.status_code == 200, r.text
            deadline = time.monotonic() + 5
            while abs(float(dash._gui["scale"].value) - 0.45) > 1e-6:  # panels at 4 Hz
                assert time.monotonic() < deadline, "the slider did not follow REST"
                time.sleep(0.05)
        assert [r.getMessage() for r in caplog.records] == []
        assert app.runtime.session.scale == pytest.approx(0.45)  # the echo changed nothing
    finally:
        httpx.post(app.base + "/api/teleop/scale", json={"scale": before}, headers=auth)


def test_the_dashboard_page_logs_no_error_or_csp_violation(app: _App) -> None:
    """Loaded through /dashboard/ with the server's CSP: nothing in the console but viser's own
    info lines (every load used to log a CSP EvalError from the sorter's embind glue)."""
    _need_browser()
    dash = app.runtime.dashboard
    assert dash is not None
    with HeadlessTab(f"{app.base}/dashboard/?token={app.token}") as tab:
        deadline = time.monotonic() + 10
        while dash.clients() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert dash.clients() >= 1, "the page never connected"
        tab.wait(2000)  # the scene and the plots arrive, the workers start
        logged = tab.console()
    unexpected = [line for line in logged if not line.startswith(VISER_OWN_WARNINGS)]
    assert unexpected == [], unexpected


# -- who gets in ---------------------------------------------------------------------------------------
def _viser_messages(*messages: Any) -> list[bytes]:
    import msgspec

    return [msgspec.msgpack.encode(m.as_serializable_dict()) for m in messages]


def _press(app: _App, url: str, button: str, **kwargs: Any) -> str:
    """Speak viser's protocol to `url`: report a camera (viser's 'connected'), press `button`.

    Returns how the socket ended: "refused <status>" at the handshake, "closed <code>", or "open".
    """
    import viser
    from viser import _messages as vm
    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    dash = app.runtime.dashboard
    assert dash is not None
    uuid = dash._gui["buttons"][button]._impl.uuid
    camera = vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(1.0, 1.0, 1.0),
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=480,
        image_width=640,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )
    press = vm.GuiUpdateMessage(uuid=uuid, updates={"value": True})
    try:
        protocols = [f"viser-v{viser.__version__}"]
        with connect(url, subprotocols=protocols, max_size=None, **kwargs) as ws:  # type: ignore[arg-type]
            try:
                for raw in _viser_messages(camera, press):
                    ws.send(raw)
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                return "open"
            except ConnectionClosed as exc:
                return f"closed {exc.rcvd.code if exc.rcvd else None}"
    except InvalidStatus as exc:
        return f"refused {exc.response.status_code}"
    return "open"


def test_no_token_foreign_origin_or_viser_port_cannot_press_a_control(app: _App) -> None:
    from server.dashboard.gate import COOKIE, cookie_value

    rt = app.runtime
    dash = rt.dashboard
    assert dash is not None
    rt.session.clear_estop()
    before = rt.session.state
    relay = f"ws://127.0.0.1:{app.port}/dashboard"
    good_cookie = {"Cookie": f"{COOKIE}={cookie_value(app.token)}"}
    ours = {"Origin": app.base}
    refused_before = dash.refused
    attempts = {
        "no token": _press(app, relay, "estop", additional_headers=ours),
        "wrong token": _press(app, relay + "?token=wrong", "estop", additional_headers=ours),
        "wrong cookie": _press(
            app, relay, "estop", additional_headers={**ours, "Cookie": f"{COOKIE}=0123abcd"}
        ),
        "foreign origin": _press(
            app,
            relay,
            "estop",
            additional_headers={**good_cookie, "Origin": "https://evil.example"},
        ),
        "viser's own port": _press(app, f"ws://127.0.0.1:{dash.port}", "estop"),
        "viser's port, page's origin": _press(
            app, f"ws://127.0.0.1:{dash.port}", "estop", additional_headers=ours
        ),
    }
    time.sleep(0.3)
    assert rt.session.state is before is not TeleopState.ESTOPPED, attempts  # no e-stop got in
    for who in ("no token", "wrong token", "wrong cookie", "foreign origin"):
        assert attempts[who] == "refused 403", (who, attempts[who])
    for who in ("viser's own port", "viser's port, page's origin"):
        assert attempts[who] == "closed 1008", (who, attempts[who])
    assert dash.refused == refused_before + 2

    # The same press through the door, with the cookie and our Origin, works.
    assert _press(app, relay, "estop", additional_headers={**good_cookie, **ours}) == "open"
    deadline = time.monotonic() + 3
    while rt.session.state is not TeleopState.ESTOPPED and time.monotonic() < deadline:
        time.sleep(0.05)
    assert rt.session.state is TeleopState.ESTOPPED
    rt.session.clear_estop()
    # ...and ?token= on the socket URL works too (scripts without cookies).
    assert _press(app, relay + f"?token={app.token}", "estop", additional_headers=ours) == "open"
    deadline = time.monotonic() + 3
    while rt.session.state is not TeleopState.ESTOPPED and time.monotonic() < deadline:
        time.sleep(0.05)
    assert rt.session.state is TeleopState.ESTOPPED
    rt.session.clear_estop()


def test_the_page_needs_the_token_and_a_wrong_one_gets_no_cookie(app: _App) -> None:
    with httpx.Client(base_url=app.base, timeout=10) as client:
        assert client.get("/dashboard/").status_code == 401
        wrong = client.get("/dashboard/?token=nope")
        assert wrong.status_code == 401 and "set-cookie" not in wrong.headers
        assert "token" in wrong.text  # says what to open
        assert client.get("/dashboard/").status_code == 401
        hop = client.get(f"/dashboard?token={app.token}")  # no slash: sent on, token and all
        assert hop.status_code == 307 and hop.headers["location"].startswith("/dashboard/?")
        assert client.get(hop.headers["location"]).status_code == 303
        assert client.get("/dashboard/").status_code == 200
