"""The operator dashboard: a viser server on a private loopback port, an observer of the runtime.

Browsers never reach viser directly: the xrteach server serves its page at `/dashboard/` and relays
its socket after the token and Origin checks (server/dashboard/gate.py). viser's own port admits
only the relay (a per-start secret header) and GUI events count only from admitted clients.

Threads: viser runs its own asyncio loop thread (`viser`) and a pool for GUI callbacks
(`viser-gui`); the dashboard adds one thread, `dashboard`, that copies snapshots out of the
runtime and pushes them to viser at
`rate_hz` (2 Hz while nobody is watching). Nothing here is on the control path: the control loop
never waits for the dashboard, and viser drops superseded pose messages for a slow browser, so a
slow client gets fewer updates. The GUI callbacks call the same service objects as REST
(`runtime.session`, `runtime.robot`, and `runtime.recorder` when recording is available).
"""

from __future__ import annotations

import contextlib
import hmac
import io
import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel

from server.dashboard.gate import PROXY_HEADER
from server.messages import (
    LayerBody,
    MessageError,
    ScaleBody,
    StartBody,
    TaskStatus,
    check_field,
)
from server.session import MAX_SCALE, MIN_SCALE, SessionError
from server.text import printable
from server.worker import OBSERVER_NICE, Worker, name_new_threads, name_this_thread

if TYPE_CHECKING:
    import viser

    from server.dashboard.scene import RobotScene
    from server.runtime import Runtime

log = logging.getLogger(__name__)

PLOT_WINDOW_S = 30.0
PLOT_HZ = 2.0
PANEL_HZ = 4.0
CAMERA_HZ = 2.0
CAMERA_THUMB_WIDTH = 240
IDLE_HZ = 2.0
CONFIRM_S = 5.0  # Home / Recover: the second press must come within this [s]


def _quiet_private_port() -> None:
    """viser's socket server (logger websockets.server) logs "server listening on
    127.0.0.1:<port>" at INFO: its records go to debug, so the private port is never told."""
    logger = logging.getLogger("websockets.server")
    if not any(isinstance(f, _AtDebug) for f in logger.filters):
        logger.addFilter(_AtDebug())


class _AtDebug(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno <= logging.INFO:
            record.levelno, record.levelname = logging.DEBUG, "DEBUG"
            return logging.getLogger(record.name).isEnabledFor(logging.DEBUG)
        return True


def _md(text: object) -> str:
    """Text from a dataset or a client, shown literally in the dashboard's markdown."""
    out = printable(text)
    for ch in "\\`*_{}[]<>()#+!|~":
        out = out.replace(ch, "\\" + ch)
    return out


SUCCESS_CELL = {True: "yes", False: "no", None: "–"}


def task_text(task: TaskStatus, teleop_state: str) -> str:
    """The task's state in a few words: SUCCESS (at which step), in progress while someone
    drives (the session engaged), else waiting: the scene's step counter climbs regardless."""
    if task.success:
        return f"**SUCCESS** at step {task.success_step}"
    if teleop_state == "engaged":
        return f"in progress (step {task.step})"
    return f"waiting: nobody drives (teleop {teleop_state})"


class Dashboard:
    """`start()` serves it (the real port in `.port`), `stop()` ends it."""

    def __init__(
        self,
        runtime: Runtime,
        *,
        port: int = 0,
        public_url: str = "/dashboard/",
        rate_hz: float = 30.0,
    ) -> None:
        self.runtime = runtime
        self.host = "127.0.0.1"  # never another interface: the way in is the server's /dashboard
        self.requested_port = port
        self.public_url = public_url
        self.proxy_secret = secrets.token_urlsafe(24)  # the relay's pass to viser's port
        self.admitted: set[int] = set()  # viser client ids that came through the relay
        self.refused = 0
        self.dropped = 0  # messages of clients that were not admitted, dropped undispatched
        self.events_refused = 0  # GUI values refused by the rules of server/messages.py
        # GUI input uuid → the body and field of server/messages.py its value must fit.
        self._event_rules: dict[str, tuple[type[BaseModel], str, str]] = {}
        self.rate_hz = min(rate_hz, 30.0)
        self.server: viser.ViserServer | None = None
        self.scene: RobotScene | None = None
        self.port: int | None = None
        self.message = ""
        self.callbacks: dict[str, Callable[[], object]] = {}  # what each GUI control runs
        self.updates = 0
        self.update_ms: deque[float] = deque(maxlen=512)
        self._stats_lock = threading.Lock()
        self._worker = Worker("dashboard", self._run, join_timeout_s=5.0, nice=OBSERVER_NICE)
        self._plot_t: deque[float] = deque()
        self._plot_rows: deque[tuple[float, ...]] = deque()
        self._last_commanded = 0
        self._gui: dict[str, Any] = {}
        self._armed: dict[str, float] = {}

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        import viser

        from server.dashboard.scene import RobotScene

        # viser prints its own URL box and its socket server logs where it listens: that port is
        # private (browsers use /dashboard/), so the box goes nowhere and the log line to debug.
        _quiet_private_port()
        before = threading.enumerate()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        name_new_threads(before, "viser")  # its server's event loop
        self.port = self.server.get_port()
        self._gate_viser_port(self.server)
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.server.gui.set_panel_label(f"xrteach · {self.runtime.spec.setup}")
        cam = self.server.initial_camera
        cam.position = (1.8, -1.2, 1.2)
        cam.look_at = (0.45, 0.3, 0.3)
        cam.up = (0.0, 0.0, 1.0)
        self.scene = RobotScene(self.server, self.runtime)
        self._build_gui()
        self._worker.start()
        log.info("dashboard (viser) on %s", self.url)

    def stop(self) -> None:
        self._worker.stop()
        if self.server is not None:
            self.server.stop()
            self.server = None

    def _gate_viser_port(self, server: viser.ViserServer) -> None:
        """viser's port is no door: a connection without the relay's secret header is closed,
        and no message of it is ever dispatched.

        viser runs its connect callbacks before it reads the first message from the socket, but
        messages that arrive before the close are still read after it: so every message passes
        the gate (`_handle_incoming_message`, server-wide and the refused connection's own) and
        one from a client that was not admitted is dropped, before any handle changes, anything
        is broadcast or the client counts as a view. An admitted client's GUI values must fit
        the field of server/messages.py their input stands for (`_event_rules`). This reaches
        into viser's socket server (`_websock_server`, `_live_connections`,
        `_handle_incoming_message`, viser 1.x); if that is gone the dashboard does not start
        rather than run without the gate.
        """
        from viser import _messages as vm

        infra = getattr(server, "_websock_server", None)
        live = getattr(infra, "_live_connections", None)
        dispatch = getattr(infra, "_handle_incoming_message", None)
        if infra is None or not isinstance(live, dict) or dispatch is None:
            server.stop()
            raise RuntimeError(
                "this viser version hides its socket server: the dashboard cannot be gated; "
                "install viser 1.1 (pyproject.toml) or run with --no-dashboard"
            )

        async def gated(client_id: int, message: Any) -> None:
            if client_id not in self.admitted:
                self.dropped += 1
                return
            if isinstance(message, vm.GuiUpdateMessage) and not self._event_fits(message):
                return
            await dispatch(client_id, message)

        async def drop(_client_id: int, _message: Any) -> None:
            self.dropped += 1

        infra._handle_incoming_message = gated

        async def admit(conn: Any) -> None:
            connection = live.get(conn.client_id)
            request = getattr(connection, "request", None)
            given = request.headers.get(PROXY_HEADER, "") if request is not None else ""
            if hmac.compare_digest(given.encode(), self.proxy_secret.encode()):
                self.admitted.add(conn.client_id)
                return
            conn._handle_incoming_message = drop  # its per-connection handlers (the camera)
            self.refused += 1
            log.warning("dashboard: refused a connection to viser's port (not through /dashboard)")
            if connection is not None:
                await connection.close(1008, "open the dashboard through the xrteach server")

        async def forget(conn: Any) -> None:
            self.admitted.discard(conn.client_id)

        infra.on_client_connect(admit)
        infra.on_client_disconnect(forget)

    def _event_fits(self, message: Any) -> bool:
        """An admitted client's value for one of our inputs, checked by the rule of every door
        (server/messages.py) before viser casts it (viser would make "no" a True checkbox)."""
        rule = self._event_rules.get(message.uuid)
        if rule is None:
            return True
        model, field, kind = rule
        updates = message.updates
        try:
            if set(updates) != {"value"}:
                raise MessageError("bad_value", f"{kind}: only its value can be changed")
            value = updates["value"]
            if not (field == "task" and value == ""):  # an emptied box: Record says why
                check_field(model, field, value, kind)
        except MessageError as exc:
            self.events_refused += 1
            log.info("dashboard: refused a %s value: %s", kind, exc.message)
            self.message = f"{kind}: {exc.message}"
            if "message" in self._gui:
                self._gui["message"].content = self.message
            return False
        return True

    @property
    def url(self) -> str:
        """Where browsers open it (the xrteach server's /dashboard/; add ?token= to log in)."""
        return self.public_url

    def info(self) -> dict[str, Any]:
        with self._stats_lock:
            ms = np.array(self.update_ms) if self.update_ms else np.zeros(1)
        return {
            "url": self.url,
            "refused": self.refused,
            "clients": self.clients(),
            "updates": self.updates,
            "update_ms_p50": round(float(np.percentile(ms, 50)), 3),
            "update_ms_p99": round(float(np.percentile(ms, 99)), 3),
        }

    def clients(self) -> int:
        """Browsers watching through the relay (a client of viser's own port is never one)."""
        if self.server is None:
            return 0
        return sum(1 for cid in self.server.get_clients() if cid in self.admitted)

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        """Show or hide "robot", "hands", "targets" (the GUI checkboxes; tests compare shots)."""
        scene = self.scene
        assert scene is not None
        if layer == "robot":
            scene.robot_root.visible = visible
        elif layer == "hands":
            scene.hands_root.visible = visible
        elif layer == "targets":
            for h in [*scene.target_frames.values(), *scene.ee_frames.values()]:
                h.visible = visible
        else:
            raise ValueError(f"unknown layer {layer!r}")

    # -- actions (the GUI's callbacks; same service layer as REST) -----------------------------------
    def _act(self, what: str, fn: Callable[[], object]) -> str:
        try:
            fn()
            self.message = f"{what}: ok"
        except SessionError as exc:
            self.message = f"{what}: {exc.message}"
        except Exception as exc:  # a dashboard button must never take the server down
            log.exception("dashboard action %s failed", what)
            self.message = f"{what} failed: {exc}"
        self.runtime.status_changed()
        if "message" in self._gui:
            self._gui["message"].content = self.message
        return self.message

    def engage(self) -> str:
        return self._act("engage", self.runtime.session.engage)

    def pause(self) -> str:
        return self._act("pause", lambda: self.runtime.session.pause("paused from the dashboard"))

    def estop(self) -> str:
        return self._act("e-stop", lambda: self.runtime.session.estop("e-stop from the dashboard"))

    def clear_estop(self) -> str:
        return self._act("clear e-stop", self.runtime.session.clear_estop)

    def set_scale(self, scale: float) -> str:
        return self._act(f"scale {scale:.2f}", lambda: self.runtime.session.set_scale(scale))

    def reset_sim(self) -> str:
        return self._act("sim reset", self.runtime.reset_sim)

    def _confirmed(self, what: str) -> bool:
        """Moving or re-arming the robot takes two presses within CONFIRM_S (the confirmation)."""
        now = time.monotonic()
        armed = self._armed.get(what)
        if armed is not None and now - armed <= CONFIRM_S:
            self._armed.pop(what)
            return True
        self._armed[what] = now
        self.message = f"{what}: check the robot's surroundings are clear, then press again"
        if "message" in self._gui:
            self._gui["message"].content = self.message
        return False

    def home(self) -> str:
        if not self._confirmed("home"):
            return self.message
        return self._act("home", self.runtime.home)

    def recover(self) -> str:
        if not self._confirmed("recover"):
            return self.message
        return self._act("recover", self.runtime.recover)

    @property
    def recorder(self) -> Any:
        return getattr(self.runtime, "recorder", None)

    def record(self, task: str) -> str:
        rec = self.recorder
        if rec is None:
            self.message = "recording not available on this server"
            return self.message
        return self._act(f"record '{printable(task)}'", lambda: rec.start(task))

    def stop_recording(self, keep: bool) -> str:
        rec = self.recorder
        if rec is None:
            self.message = "recording not available on this server"
            return self.message
        return self._act("stop (keep)" if keep else "stop (discard)", lambda: rec.stop(keep=keep))

    # -- GUI -------------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        import viser.uplot as uplot

        assert self.server is not None
        gui = self.server.gui
        g = self._gui
        with gui.add_folder("Status"):
            g["status"] = gui.add_markdown("starting …")
        with gui.add_folder("Teleop"):
            engage = gui.add_button("Engage", color="green")
            pause = gui.add_button("Pause")
            scale = gui.add_slider(
                "Motion scale",
                min=MIN_SCALE,
                max=MAX_SCALE,
                step=0.05,
                initial_value=self.runtime.session.scale,
            )
            estop = gui.add_button("E-STOP", color="red")
            clear = gui.add_button("Clear e-stop")
            home = gui.add_button("Home (press twice)")
            recover = gui.add_button("Recover (press twice)")
            reset = gui.add_button("Reset sim") if self.runtime.robot.sim is not None else None
        with gui.add_folder("Recording"):
            task = gui.add_text("Task", initial_value="")
            record = gui.add_button("Record", color="red")
            keep = gui.add_button("Stop · keep")
            discard = gui.add_button("Stop · discard")
            g["episodes"] = gui.add_markdown("")
        g["message"] = gui.add_markdown("")
        with gui.add_folder("Plots (last 30 s)"):
            empty = (np.zeros(1), np.zeros(1))
            x = uplot.Series(label="t − now [s]")
            # Seconds before now, not Unix dates (uPlot's x scale is a time scale by default).
            seconds = {"x": uplot.Scale(time=False, range=(-PLOT_WINDOW_S, 0.0))}
            g["plot_rate"] = gui.add_uplot(
                data=empty,
                series=(x, uplot.Series(label="input Hz", stroke="#2a7", width=2)),
                title="input rate [Hz]",
                scales=seconds,
                aspect=2.5,
            )
            g["plot_latency"] = gui.add_uplot(
                data=(np.zeros(1),) * 3,
                series=(
                    x,
                    uplot.Series(label="p50", stroke="#27c", width=2),
                    uplot.Series(label="p99", stroke="#c52", width=2),
                ),
                title="pipeline latency [ms]",
                scales=seconds,
                aspect=2.5,
            )
            g["plot_ik"] = gui.add_uplot(
                data=(np.zeros(1),) * 3,
                series=(
                    x,
                    uplot.Series(label="p50", stroke="#27c", width=2),
                    uplot.Series(label="p99", stroke="#c52", width=2),
                ),
                title="IK solve [ms]",
                scales=seconds,
                aspect=2.5,
            )
        with gui.add_folder("Show"):
            layers = {
                name: gui.add_checkbox(name, initial_value=True)
                for name in ("robot", "hands", "targets")
            }
        self._cameras_folder = gui.add_folder("Cameras")
        g["cameras"] = {}

        self.callbacks = {
            "engage": self.engage,
            "pause": self.pause,
            "scale": lambda: self.set_scale(float(scale.value)),
            "estop": self.estop,
            "clear_estop": self.clear_estop,
            "reset_sim": self.reset_sim,
            "home": self.home,
            "recover": self.recover,
            "record": lambda: self.record(str(task.value)),
            "stop_keep": lambda: self.stop_recording(True),
            "stop_discard": lambda: self.stop_recording(False),
        }
        bound: list[tuple[Any, str]] = [
            (engage, "engage"),
            (pause, "pause"),
            (estop, "estop"),
            (clear, "clear_estop"),
            (home, "home"),
            (recover, "recover"),
            (record, "record"),
            (keep, "stop_keep"),
            (discard, "stop_discard"),
        ]
        if reset is not None:  # a real robot cannot be teleported: Home is its reset
            bound.append((reset, "reset_sim"))
        for handle, name in bound:
            handle.on_click(self._runner(name))
        scale.on_update(self._runner("scale"))
        for name, box in layers.items():
            box.on_update(self._layer_toggle(name, box))
        g["scale"] = scale
        g["task"] = task
        g["layers"] = layers
        self._event_rules = {
            task._impl.uuid: (StartBody, "task", "task"),
            scale._impl.uuid: (ScaleBody, "scale", "scale"),
            **{
                box._impl.uuid: (LayerBody, "visible", f"show {name}")
                for name, box in layers.items()
            },
        }
        g["buttons"] = {name: handle for handle, name in bound}

    def _runner(self, name: str) -> Callable[[Any], None]:
        def run(event: Any) -> None:
            name_this_thread("viser-gui")  # viser's callback pool
            client_id = getattr(event, "client_id", None)
            if client_id is None:  # viser echoes the server's own assignment (the scale sync)
                return
            if client_id not in self.admitted:
                log.warning("dashboard: ignored %s from a client that was not admitted", name)
                return
            self.callbacks[name]()

        return run

    def _layer_toggle(self, name: str, box: Any) -> Callable[[Any], None]:
        def toggle(_event: Any) -> None:
            name_this_thread("viser-gui")
            self.set_layer_visible(name, bool(box.value))

        return toggle

    # -- the dashboard thread ----------------------------------------------------------------------
    def _run(self, stop: threading.Event) -> None:
        next_panel = next_plot = next_cam = 0.0
        while not stop.is_set():
            t0 = time.monotonic()
            watched = self.clients() > 0
            try:
                assert self.scene is not None
                self.scene.update()
                if t0 >= next_panel:
                    self._update_panels()
                    next_panel = t0 + 1.0 / PANEL_HZ
                if t0 >= next_plot:
                    self._update_plots(t0)
                    next_plot = t0 + 1.0 / PLOT_HZ
                if watched and t0 >= next_cam:
                    self._update_cameras()
                    next_cam = t0 + 1.0 / CAMERA_HZ
            except Exception:  # the dashboard must never take the server down
                log.exception("dashboard update failed")
            with self._stats_lock:
                self.updates += 1
                self.update_ms.append((time.monotonic() - t0) * 1e3)
            period = 1.0 / (self.rate_hz if watched else IDLE_HZ)
            stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def _update_panels(self) -> None:
        rt = self.runtime
        st = rt.status_model()  # the same typed status as REST and the socket
        teleop, inp, rec, lat = st.teleop, st.input, st.recording, st.latency_ms
        lines = [
            f"**Setup** `{rt.spec.setup}` ({st.robot.backend})  ",
            f"**Teleop** **{teleop.state.upper()}** — {teleop.reason}  ",
            f"**Operator** {'connected' if teleop.operator_connected else 'not connected'}  ",
            f"**Input** {inp.rate_hz:.0f} Hz · scale {teleop.scale:.2f}  ",
            f"**Pipeline** p50 {lat.pipeline_p50:.2f} ms · p99 {lat.pipeline_p99:.2f} ms  ",
            f"**Uptime** {st.server.uptime_s:.0f} s · viewers {self.clients()}  ",
        ]
        health = st.robot.health
        if not health.ok:
            what = health.fault_text or health.last_error or "not connected"
            lines.append(f"**ROBOT FAULT** {what} — check the robot, then Recover (press twice)  ")
        if st.robot.homing:
            lines.append("**Homing** moving to the home configuration  ")
        task = st.robot.task
        if task is not None:  # the setup's task and its success check (LIBERO, our scenes)
            what = _md(task.language or task.name)
            lines.append(f"**Task** {what} — {task_text(task, teleop.state)}  ")
        if self.recorder is None:
            lines.append("**Recording** not available on this server")
        elif rec.active:
            lines.append(
                f"**Recording** episode {rec.episode_index} · {rec.frames} frames"
                f" · {_md(rec.task or '')}"
            )
        else:
            lines.append("**Recording** idle")
        text = "\n".join(lines)
        if self._gui["status"].content != text:
            self._gui["status"].content = text
        if abs(float(self._gui["scale"].value) - rt.session.scale) > 1e-6:
            self._gui["scale"].value = rt.session.scale
        self._update_episodes()

    def _update_episodes(self) -> None:
        rec = self.recorder
        if rec is None:
            text = "*recording not available*"
        else:
            try:
                episodes = rec.episodes()
            except Exception as exc:
                episodes = []
                log.debug("episode list failed: %s", exc)
            rows = [
                f"| {e.get('index', '?')} | {_md(e.get('task', ''))} | {e.get('duration_s', 0):.1f} "
                f"| {SUCCESS_CELL[e.get('success')]} |"
                for e in episodes[-10:]
            ]
            text = (
                f"{len(episodes)} episode(s); the last ones:\n\n"
                "| # | task | s | success |\n|---|---|---|---|\n" + "\n".join(rows)
                if rows
                else "*no episodes yet*"
            )
        if self._gui["episodes"].content != text:
            self._gui["episodes"].content = text

    def _update_plots(self, now: float) -> None:
        tel = self.runtime.telemetry
        commanded = tel.frames_commanded
        new = max(0, commanded - self._last_commanded)
        self._last_commanded = commanded
        recent = tel.recent(min(new, 1024)) if new else None
        p50 = p99 = ik50 = ik99 = np.nan
        if recent is not None and len(recent["pipeline_ms"]):
            p50, p99 = np.percentile(recent["pipeline_ms"], [50, 99])
            ik50, ik99 = np.percentile(recent["ik_ms"], [50, 99])
        t = now - self.runtime.started_ns / 1e9
        self._plot_t.append(t)
        self._plot_rows.append((tel.input_rate.rate(), p50, p99, ik50, ik99))
        while self._plot_t and self._plot_t[0] < t - PLOT_WINDOW_S:
            self._plot_t.popleft()
            self._plot_rows.popleft()
        ts = np.array(self._plot_t) - t
        rows = np.array(self._plot_rows, dtype=np.float64).reshape(-1, 5)
        self._gui["plot_rate"].data = (ts, rows[:, 0])
        self._gui["plot_latency"].data = (ts, rows[:, 1], rows[:, 2])
        self._gui["plot_ik"].data = (ts, rows[:, 3], rows[:, 4])

    def _camera_sources(self) -> dict[str, Any]:
        """The hook for camera thumbnails: `runtime.cameras` or the recorder's cameras."""
        cams = getattr(self.runtime, "cameras", None)
        if cams is None and self.recorder is not None:
            cams = getattr(self.recorder, "cameras", None)
        return dict(cams) if cams else {}

    def _update_cameras(self) -> None:
        assert self.server is not None
        for name, cam in self._camera_sources().items():
            frame = cam.latest()
            if frame is None:
                continue
            rgb = np.asarray(frame.rgb)
            step = max(1, rgb.shape[1] // CAMERA_THUMB_WIDTH)
            thumb = np.ascontiguousarray(rgb[::step, ::step])
            handles = self._gui["cameras"]
            if name not in handles:
                with self._cameras_folder:
                    handles[name] = self.server.gui.add_image(
                        thumb, label=name, format="jpeg", jpeg_quality=70
                    )
            else:
                handles[name].image = thumb
