"""The robot twin: the scene GLB (a node per body, true sizes, cached) and the XRP1 pose stream."""

from __future__ import annotations

import io
import itertools
import json
import logging
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from websockets.sync.client import connect

from robots.spec import ArmSpec, RobotSpec
from server.geometry import VISIBLE_GROUPS
from server.twin import poses
from server.twin.export import build_glb, cache_path, load_or_build
from server.twin.scene import SceneInfo
from tests.conftest import RunningServer

VECTORS = json.loads((Path(__file__).parent / "data" / "twin_poses.json").read_text())["vectors"]

PRIMITIVES_XML = """
<mujoco>
  <compiler angle="radian"/>
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.1 0 0  0 0.2 0  0 0 0.3"/>
    <hfield name="terrain" nrow="3" ncol="3" size="1 1 0.1 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <geom name="ground" type="hfield" hfield="terrain" rgba="0.3 0.6 0.3 1"/>
    <body name="base" pos="0 0 0.1">
      <geom type="box" size="0.1 0.2 0.05" rgba="1 0 0 1"/>
      <body name="link1" pos="0 0 0.2">
        <joint name="j1" type="hinge" axis="0 0 1" range="-1 1"/>
        <geom type="sphere" size="0.04" pos="0.05 0 0" rgba="0 1 0 1"/>
        <geom type="cylinder" size="0.02 0.1" quat="0.7071068 0.7071068 0 0" rgba="0 1 0 1"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="j2" type="hinge" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" size="0.03 0.08" rgba="0 0 1 0.5"/>
          <geom type="ellipsoid" size="0.01 0.02 0.03" pos="0 0 0.12" rgba="0 0 1 1"/>
          <site name="ee" pos="0 0 0.15"/>
          <body name="tip" pos="0 0 0.2">
            <geom type="mesh" mesh="tetra" rgba="1 1 0 1"/>
          </body>
        </body>
      </body>
    </body>
    <body name="hidden" pos="1 0 0">
      <geom type="box" size="0.1 0.1 0.1" group="3"/>
    </body>
  </worldbody>
</mujoco>
"""

# (body, expected AABB in the body frame: min, max) from the MJCF sizes above.
EXPECTED_BOUNDS = {
    "base": ([-0.1, -0.2, -0.05], [0.1, 0.2, 0.05]),
    "link1": ([-0.02, -0.1, -0.04], [0.09, 0.1, 0.04]),  # sphere at x=0.05, cylinder along y
    "link2": ([-0.03, -0.03, -0.11], [0.03, 0.03, 0.15]),  # capsule 0.08+0.03, ellipsoid to 0.15
    "tip": ([0.0, 0.0, 0.0], [0.1, 0.2, 0.3]),
}


def _spec(setup: str = "primitives") -> RobotSpec:
    return RobotSpec(
        setup=setup,
        description="test scene",
        arms=(ArmSpec(name="right", joint_names=("j1", "j2"), ee_site="ee", home_q=(0.0, 0.0)),),
        control_rate_hz=100.0,
        kinematic_model=lambda: mujoco.MjModel.from_xml_string(PRIMITIVES_XML),
    )


def _load(glb: bytes) -> trimesh.Scene:
    scene = trimesh.load(io.BytesIO(glb), file_type="glb", force="scene")
    assert isinstance(scene, trimesh.Scene)
    return scene


def _gltf_node_names(glb: bytes) -> set[str]:
    """Node names as a glTF loader sees them (the JSON chunk of the GLB)."""
    n = int.from_bytes(glb[12:16], "little")
    return {node.get("name") for node in json.loads(glb[20 : 20 + n])["nodes"]}


def _body_frame_bounds(scene: trimesh.Scene, node: str) -> np.ndarray:
    """AABB (2, 3) of the node's meshes, in the node's own frame."""
    T_world_node, _ = scene.graph.get(node)
    inv = np.linalg.inv(T_world_node)
    points = []
    for child in scene.graph.transforms.children.get(node, []):
        T, geom = scene.graph.get(child)
        if geom is None:
            continue
        v = trimesh.transform_points(scene.geometry[geom].vertices, inv @ T)
        points.append(v)
    all_points = np.vstack(points)
    return np.stack([all_points.min(axis=0), all_points.max(axis=0)])


def test_every_visual_body_is_a_node_with_the_geom_sizes_and_bad_geoms_are_logged_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    model = mujoco.MjModel.from_xml_string(PRIMITIVES_XML)
    with caplog.at_level(logging.WARNING):
        info = SceneInfo(model, _spec())
    glb = build_glb(info)
    scene = _load(glb)
    assert set(info.names) <= _gltf_node_names(glb)
    assert info.names == ["base", "link1", "link2", "tip"]  # not the group-3 body, nor the floor
    for name in info.names:
        assert name in scene.graph.nodes
    for name, (lo, hi) in EXPECTED_BOUNDS.items():
        bounds = _body_frame_bounds(scene, name)
        np.testing.assert_allclose(bounds[0], lo, atol=2e-3, err_msg=name)
        np.testing.assert_allclose(bounds[1], hi, atol=2e-3, err_msg=name)
    skipped = [r.getMessage() for r in caplog.records if "left out" in r.getMessage()]
    assert len(skipped) == 1 and "ground" in skipped[0] and "HFIELD" in skipped[0]
    assert info.skipped == [skipped[0].split("left out ", 1)[1]]
    # The translucent capsule keeps its alpha.
    alphas = sorted(float(g.visual.material.baseColorFactor[3]) for g in scene.geometry.values())
    assert alphas[0] == pytest.approx(128, abs=1) and alphas[-1] == 255


def test_panda_glb_has_every_visual_body_with_its_mesh_extents() -> None:
    from robots.registry import get_setup

    robot = get_setup("panda").make_sim()
    model = robot.model  # type: ignore[attr-defined]
    info = SceneInfo(model, robot.spec)
    glb = build_glb(info)
    scene = _load(glb)
    assert set(info.names) <= _gltf_node_names(glb)
    faces = sum(len(g.faces) for g in scene.geometry.values())
    assert faces < 60_000, f"{faces} triangles: the meshes were not decimated"
    with_visuals = {
        int(model.geom_bodyid[g])
        for g in range(model.ngeom)
        if int(model.geom_group[g]) in VISIBLE_GROUPS
        and model.geom_rgba[g][3] > 0.01
        and int(model.geom_type[g]) != mujoco.mjtGeom.mjGEOM_PLANE
    }
    assert with_visuals <= set(info.body_ids.tolist())
    for b in with_visuals:
        node = info.names[list(info.body_ids).index(b)]
        assert node in scene.graph.nodes
        # Reference: the body's visual mesh vertices straight from MuJoCo, in the body frame.
        pts = []
        for g in range(model.ngeom):
            if int(model.geom_bodyid[g]) != b or int(model.geom_group[g]) not in VISIBLE_GROUPS:
                continue
            if int(model.geom_type[g]) != mujoco.mjtGeom.mjGEOM_MESH:
                break  # primitive bodies (table, cube) are covered by the test above
            m = int(model.geom_dataid[g])
            v = model.mesh_vert[
                model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]
            ]
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, model.geom_quat[g])
            pts.append(v @ R.reshape(3, 3).T + model.geom_pos[g])
        else:
            if not pts:
                continue
            ref = np.vstack(pts)
            bounds = _body_frame_bounds(scene, node)
            # Meshes are decimated (MAX_MESH_FACES): the silhouette moves by at most millimetres.
            np.testing.assert_allclose(bounds[0], ref.min(axis=0), atol=3e-3, err_msg=node)
            np.testing.assert_allclose(bounds[1], ref.max(axis=0), atol=3e-3, err_msg=node)
    # The world body (table) must not collide with the writer's root frame.
    assert {"world_0", "link1", "link7", "hand", "left_finger"} <= set(info.names)


def test_glb_is_cached_by_content_outside_the_models(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XRTEACH_CACHE_DIR", str(tmp_path / "cache"))
    model = mujoco.MjModel.from_xml_string(PRIMITIVES_XML)
    info = SceneInfo(model, _spec())
    path = cache_path(info)
    assert path.parent == tmp_path / "cache" / "scenes"
    first = load_or_build(info)
    assert path.read_bytes() == first
    path.write_bytes(b"cached")  # a second load must read the file, not build again
    assert load_or_build(SceneInfo(model, _spec())) == b"cached"
    model.geom_size[2][0] = 0.2  # the base box grows: another geometry: another cache entry
    assert cache_path(SceneInfo(model, _spec())) != path


@pytest.mark.parametrize("vector", VECTORS, ids=[v["name"] for v in VECTORS])
def test_pose_encoder_and_decoder_match_the_shared_vectors(vector: dict) -> None:
    n, m = len(vector["bodies"]), len(vector["targets"])
    enc = poses.PoseEncoder(vector["scene_id"], n, m)
    data = enc.encode(
        vector["seq"],
        vector["t_ms"],
        np.array(vector["bodies"]),
        vector["targets"],
        vector["limits"],
    )
    assert data.hex() == vector["hex"]
    msg = poses.decode(bytes.fromhex(vector["hex"]))
    assert (msg.seq, msg.t_ms, msg.scene_id) == (vector["seq"], vector["t_ms"], vector["scene_id"])
    assert msg.bodies.tolist() == vector["bodies"]
    assert [None if t is None else t.tolist() for t in msg.targets] == vector["targets"]
    assert msg.limits.tolist() == vector["limits"]


def test_decoder_refuses_other_magic_and_sizes() -> None:
    data = bytes.fromhex(VECTORS[0]["hex"])
    with pytest.raises(poses.PoseMessageError, match="magic"):
        poses.decode(b"XRH1" + data[4:])
    with pytest.raises(poses.PoseMessageError, match="bytes"):
        poses.decode(data[:-1])


def test_limit_proximity_tints_only_links_near_an_arm_joint_limit() -> None:
    model = mujoco.MjModel.from_xml_string(PRIMITIVES_XML)
    info = SceneInfo(model, _spec())
    out = np.zeros(len(info.names), dtype=np.uint8)
    qpos = np.array([0.0, 0.95])  # range ±1, margin 0.2: j2 is 75 % into it
    info.limit_proximity(qpos, out)
    assert out.tolist() == [0, 0, round(255 * 0.75), 0]


def test_socket_streams_poses_of_the_scene_and_the_ee_matches_status(server: RunningServer) -> None:
    scene = server.get("/api/scene").json()
    glb = server.get("/api/scene.glb")  # httpx asks for gzip and decodes it
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    assert glb.headers["content-encoding"] == "gzip"
    assert int(glb.headers["content-length"]) < 0.75 * len(glb.content)
    assert glb.content[:4] == b"glTF"
    assert int.from_bytes(glb.content[8:12], "little") == len(glb.content)  # the GLB's own length
    assert server.get("/api/scene").json()["ready"] is True
    names = scene["bodies"]
    arm = scene["arms"][0]
    with connect(server.ws_url, max_size=None) as ws:
        t0 = time.monotonic()
        got = []
        while time.monotonic() - t0 < 1.0:
            msg = ws.recv(timeout=1.0)
            if isinstance(msg, bytes):
                got.append(poses.decode(msg))
    assert got, "no pose message in 1 s"
    assert len(got) <= 62  # at most 60 Hz
    last = got[-1]
    assert last.scene_id == scene["scene_id"] and len(last.bodies) == len(names)
    # EE site = body pose ∘ site offset, in the world frame; status reports the same site.
    p, xyzw = last.bodies[arm["body"]][:3], last.bodies[arm["body"]][3:]
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.array([xyzw[3], *xyzw[:3]], dtype=np.float64))
    site = p + R.reshape(3, 3) @ np.array(arm["site"]["position"])
    ee = np.array(server.status()["robot"]["end_effectors"][arm["name"]]["position"])
    np.testing.assert_allclose(site, ee, atol=1e-3)


def test_a_slow_socket_gets_the_newest_poses_not_a_backlog() -> None:
    """pose_loop with a socket that takes 100 ms per send, against a 60 Hz source."""
    import asyncio

    from starlette.websockets import WebSocketState

    from server.ws import Connection

    t0 = time.monotonic()

    def version_now() -> int:
        return 1 + int((time.monotonic() - t0) * 60)

    class Source:
        listeners = 0

        def subscribe(self) -> None:
            self.listeners += 1

        def unsubscribe(self) -> None:
            self.listeners -= 1

        def latest(self) -> tuple[bytes, int]:
            v = version_now()
            return v.to_bytes(4, "little"), v

    class SlowSocket:
        application_state = WebSocketState.CONNECTED

        def __init__(self) -> None:
            self.scope: dict[str, object] = {}  # no ReadStampedProtocol behind it (server/ws.py)
            self.sent: list[tuple[int, int]] = []  # (version sent, newest when the send began)

        async def send_bytes(self, data: bytes) -> None:
            self.sent.append((int.from_bytes(data, "little"), version_now()))
            await asyncio.sleep(0.1)

    source = Source()
    ws = SlowSocket()
    conn = Connection(ws, None)  # type: ignore[arg-type]

    async def run() -> None:
        task = asyncio.create_task(conn.pose_loop(type("Twin", (), {"poses": source})()))
        await asyncio.sleep(1.0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(run())
    assert source.listeners == 0, "the socket unsubscribes when its loop ends"
    versions = [v for v, _ in ws.sent]
    assert 5 <= len(versions) <= 11  # one per 100 ms send, not 60
    # Skipped, not queued: consecutive sends are about six versions apart.
    assert all(b - a >= 5 for a, b in itertools.pairwise(versions))
    # Each send starts with the newest message (the loop looks at 120 Hz: at most 1 behind).
    assert all(newest - v <= 1 for v, newest in ws.sent)
