"""WebRTC video to the headset (aiortc): one peer connection per viewer, signaling over `/ws`.

The server creates the offer (the Quest browser's `createOffer()` may never resolve), with one
send-only video transceiver per camera; the page answers. Each camera has ONE source track that
reads the camera's latest-frame slot (frames the encoder is too slow for are dropped, never
queued) and stamps the capture time into the picture (server/cameras/stamp.py); a `MediaRelay`
fans it out to every peer (each peer still encodes its own copy). VP8 is preferred, H.264
constrained baseline is offered too. A stereo camera is one track like any other: its frames are
left | right side by side (one picture, one encode, one capture time), so no viewer can get the
two eyes of different instants. A peer is closed when its socket closes, when its page stops
sending `video_stats` for `REAP_AFTER_S`, when ICE fails, and at shutdown.
"""

from __future__ import annotations

import asyncio
import contextlib
import fractions
import logging
import re
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import av
from aiortc import (
    RTCConfiguration,
    RTCIceServer,
    RTCPeerConnection,
    RTCRtpSender,
    RTCSessionDescription,
)
from aiortc.contrib.media import MediaRelay
from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

from server.cameras.base import Camera
from server.cameras.stamp import stamped
from server.config import Settings
from server.messages import OfferCamera, VideoClosed, VideoNone, VideoStats, WebrtcOffer
from server.worker import name_python_threads

log = logging.getLogger(__name__)
logging.getLogger("aioice").setLevel(logging.WARNING)  # one INFO line per ICE check otherwise

VIDEO_CLOCK_HZ = 90_000
POLL_S = 0.003  # how often a track looks for a new frame (the event loop never blocks)
REAP_AFTER_S = 6.0  # a viewer whose page stopped reporting is closed after this long
REAP_EVERY_S = 1.0

_loopback_patched = False


def use_loopback_only() -> None:
    """Gather only a 127.0.0.1 host candidate (aioice leaves loopback out by default)."""
    global _loopback_patched
    if _loopback_patched:
        return
    import aioice.ice

    aioice.ice.get_host_addresses = lambda use_ipv4, use_ipv6: ["127.0.0.1"]
    _loopback_patched = True


def loopback_candidates_only(sdp: str) -> str:
    keep = [
        line
        for line in sdp.splitlines()
        if not line.startswith("a=candidate:") or " 127.0.0.1 " in line
    ]
    return "\r\n".join(keep) + "\r\n"


def codec_preferences(preferred: str) -> list[Any]:
    """VP8 and H.264 constrained baseline (42e0xx), `preferred` first, then RTX."""
    caps = RTCRtpSender.getCapabilities("video").codecs
    vp8 = [c for c in caps if c.mimeType.lower() == "video/vp8"]
    h264 = [
        c
        for c in caps
        if c.mimeType.lower() == "video/h264"
        and str(c.parameters.get("profile-level-id", "")).lower().startswith("42e0")
    ]
    rtx = [c for c in caps if c.mimeType.lower() == "video/rtx"]
    first, second = (h264, vp8) if preferred == "h264" else (vp8, h264)
    return first + second + rtx


class CameraTrack(MediaStreamTrack):
    """A camera's frames as video: the newest frame at each `recv`, capture time stamped in."""

    kind = "video"

    def __init__(self, camera: Camera, viewers: Any, max_fps: float) -> None:
        super().__init__()
        self.camera = camera
        self._viewers = viewers  # () -> int: nobody watching, nothing is read (or rendered)
        self._min_gap_ns = int(1e9 / max_fps * 0.9)
        self._version = 0
        self._last_capture_ns = 0
        self._last_pts = -1
        self._t0_ns: int | None = None
        self.sent = 0

    async def recv(self) -> av.VideoFrame:
        while True:
            if self.readyState != "live":
                raise MediaStreamError
            if self._viewers() == 0:
                await asyncio.sleep(0.1)
                continue
            self.camera.latest()  # marks the camera as wanted (sim cameras render on demand)
            frame, version = self.camera.slot.get()
            if (
                frame is not None
                and version != self._version
                and frame.t_capture_ns - self._last_capture_ns >= self._min_gap_ns
            ):
                break
            await asyncio.sleep(POLL_S)
        self._version = version
        self._last_capture_ns = frame.t_capture_ns
        if self._t0_ns is None:
            self._t0_ns = frame.t_capture_ns
        halves = 1 if self.camera.stereo is None else 2  # a stereo pair: a stamp in each eye
        rgb = stamped(frame.rgb, frame.t_capture_ns, halves=halves)
        video = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        pts = (frame.t_capture_ns - self._t0_ns) * VIDEO_CLOCK_HZ // 1_000_000_000
        pts = max(pts, self._last_pts + 1)
        self._last_pts = pts
        video.pts = pts
        video.time_base = fractions.Fraction(1, VIDEO_CLOCK_HZ)
        self.sent += 1
        return video


Notify = Callable[[VideoClosed], Awaitable[None]]


@dataclass
class Peer:
    conn_id: int
    pc: RTCPeerConnection
    cameras: dict[str, str]  # mid → camera name
    last_seen: float = field(default_factory=time.monotonic)
    answered: bool = False
    report: dict[str, dict[str, float]] = field(default_factory=dict)  # from the page
    notify: Notify | None = None  # tells the page its peer was closed (`video_closed`)
    codec: str | None = None  # what the answer chose (its first codec)


class VideoError(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


class VideoService:
    """The cameras' WebRTC side; all methods run on the server's event loop."""

    def __init__(self, cameras: dict[str, Camera], settings: Settings) -> None:
        self.cameras = cameras
        self.settings = settings
        self.peers: dict[int, Peer] = {}
        self._relay: MediaRelay | None = None
        self._tracks: dict[str, CameraTrack] = {}
        self._reaper: asyncio.Task[None] | None = None
        self.reaped = 0
        self.ice_servers = [u.strip() for u in settings.ice_servers.split(",") if u.strip()]
        if settings.webrtc_loopback:
            use_loopback_only()

    def viewers_of(self, camera: str) -> int:
        return sum(1 for p in self.peers.values() if p.answered and camera in p.cameras.values())

    def _source(self, name: str) -> CameraTrack:
        track = self._tracks.get(name)
        if track is None or track.readyState != "live":
            track = CameraTrack(
                self.cameras[name], lambda: self.viewers_of(name), self.settings.camera_fps
            )
            self._tracks[name] = track
        return track

    async def offer(self, conn_id: int, notify: Notify | None = None) -> WebrtcOffer | VideoNone:
        """A new peer for this connection (replacing its old one) and the offer to send (or a
        `video_none` message when there are no cameras)."""
        if not self.cameras:  # not an error: the page just shows no panels
            return VideoNone(message="this server streams no cameras (--cameras)")
        await self.drop(conn_id, None)
        if self._relay is None:
            self._relay = MediaRelay()
        if self._reaper is None or self._reaper.done():
            self._reaper = asyncio.create_task(self._reap_loop(), name="video-reaper")
        config = RTCConfiguration(iceServers=[RTCIceServer(urls=u) for u in self.ice_servers])
        pc = RTCPeerConnection(configuration=config)
        transceivers = []
        prefs = codec_preferences(self.settings.stream_codec)
        for name in self.cameras:
            transceiver = pc.addTransceiver(
                self._relay.subscribe(self._source(name), buffered=False), direction="sendonly"
            )
            transceiver.setCodecPreferences(prefs)
            transceivers.append((transceiver, name))
        peer = Peer(conn_id, pc, {}, notify=notify)
        self.peers[conn_id] = peer

        @pc.on("connectionstatechange")
        async def on_state() -> None:
            if pc.connectionState in ("failed", "closed") and self.peers.get(conn_id) is peer:
                await self.drop(conn_id, f"connection {pc.connectionState}")

        await pc.setLocalDescription(await pc.createOffer())
        peer.cameras = {str(t.mid): name for t, name in transceivers}
        sdp = pc.localDescription.sdp
        if self.settings.webrtc_loopback:
            sdp = loopback_candidates_only(sdp)
        peer.last_seen = time.monotonic()
        return WebrtcOffer(
            sdp=sdp,
            cameras=[offer_camera(self.cameras[name], mid) for mid, name in peer.cameras.items()],
            ice_servers=self.ice_servers,
            server_ms=time.monotonic_ns() / 1e6,
        )

    async def answer(self, conn_id: int, sdp: Any) -> None:
        peer = self.peers.get(conn_id)
        if peer is None:
            raise VideoError("no_offer", "send video_request first: there is no offer to answer")
        if not isinstance(sdp, str) or "v=0" not in sdp:
            raise VideoError("bad_sdp", '"sdp" must be the SDP text of the answer')
        try:
            await peer.pc.setRemoteDescription(RTCSessionDescription(sdp=sdp, type="answer"))
        except Exception as exc:
            await self.drop(conn_id, None)
            raise VideoError("bad_sdp", f"the answer was refused: {exc}") from exc
        peer.answered = True
        chosen = [c for c in offered_codecs(sdp) if c.lower() != "rtx"]
        peer.codec = chosen[0] if chosen else None
        peer.last_seen = time.monotonic()
        log.info("video: viewer %d connected (%d cameras)", conn_id, len(peer.cameras))

    def report(self, conn_id: int, message: VideoStats) -> None:
        """A page's `video_stats`: its measured fps and latency per camera (and a heartbeat)."""
        peer = self.peers.get(conn_id)
        if peer is None:
            return
        peer.last_seen = time.monotonic()
        if message.cameras is None:
            return
        if not peer.report:  # its first: the peer is connected, aiortc's threads are up
            name_python_threads()
        peer.report = {
            name: {k: float(v) for k, v in stats.model_dump(exclude_none=True).items()}
            for name, stats in message.cameras.items()
            if name in self.cameras
        }

    async def drop(self, conn_id: int, reason: str | None) -> None:
        peer = self.peers.pop(conn_id, None)
        if peer is None:
            return
        if reason is not None:
            log.info("video: viewer %d closed (%s)", conn_id, reason)
            if peer.notify is not None:  # the page may still be there (a throttled tab): tell it
                with contextlib.suppress(Exception):
                    await peer.notify(VideoClosed(reason=reason))
        try:
            await peer.pc.close()
        except Exception:  # closing must not fail the caller (disconnect, shutdown)
            log.exception("video: closing viewer %d failed", conn_id)

    async def _reap_loop(self) -> None:
        while True:
            await asyncio.sleep(REAP_EVERY_S)
            now = time.monotonic()
            for conn_id, peer in list(self.peers.items()):
                if now - peer.last_seen > REAP_AFTER_S:
                    self.reaped += 1
                    await self.drop(conn_id, f"no video_stats for {REAP_AFTER_S:.0f} s")

    async def close(self) -> None:
        """Shutdown: every peer, the source tracks and the reaper."""
        for conn_id in list(self.peers):
            await self.drop(conn_id, None)
        for track in self._tracks.values():
            track.stop()
        self._tracks.clear()
        if self._reaper is not None:
            self._reaper.cancel()
            self._reaper = None

    def summary(self) -> dict[str, Any]:
        now = time.monotonic()
        cameras: dict[str, Any] = {}
        for name, cam in self.cameras.items():
            entry: dict[str, Any] = {
                "kind": cam.kind,
                "size": [cam.width, cam.height],
                **cam.stats.summary(wanted=cam.wanted(now)),
                "viewers": self.viewers_of(name),
            }
            if cam.stereo is not None:
                entry["stereo"] = {
                    "baseline_m": cam.stereo.baseline_m,
                    "hfov_deg": cam.stereo.hfov_deg,
                }
            reports = [p.report[name] for p in self.peers.values() if name in p.report]
            if reports:
                entry["displayed_fps"] = [round(r.get("fps", 0.0), 1) for r in reports]
                p50 = [r["latency_p50_ms"] for r in reports if "latency_p50_ms" in r]
                p95 = [r["latency_p95_ms"] for r in reports if "latency_p95_ms" in r]
                entry["latency_ms"] = {
                    "p50": round(max(p50), 1) if p50 else None,
                    "p95": round(max(p95), 1) if p95 else None,
                }
            cameras[name] = entry
        return {
            "cameras": cameras,
            "viewers": sum(1 for p in self.peers.values() if p.answered),
            "codec": self.settings.stream_codec,
            "viewer_codecs": [p.codec for p in self.peers.values() if p.answered],
            "reaped": self.reaped,
        }


def offer_camera(camera: Camera, mid: str) -> OfferCamera:
    """How the offer describes a camera's track (a stereo one: its layout, baseline and FOV)."""
    stereo = camera.stereo
    return OfferCamera(
        name=camera.name,
        mid=mid,
        width=camera.width,
        height=camera.height,
        kind=camera.kind,
        layout="mono" if stereo is None else "side_by_side",
        baseline_m=None if stereo is None else stereo.baseline_m,
        hfov_deg=None if stereo is None else stereo.hfov_deg,
    )


_SDP_CODEC = re.compile(r"a=rtpmap:\d+ ([A-Za-z0-9]+)/")


def offered_codecs(sdp: str) -> list[str]:
    """Codec names in an SDP, in order (tests, logs)."""
    return _SDP_CODEC.findall(sdp)
