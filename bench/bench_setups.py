"""Per-setup benchmarks: control pipeline cost at each setup's rate, dexterous retargeting cost, and
fingertip error of our retargeting vs the reference's joint-angle copy on the same hand motions.

`run() -> dict` (wired into bench/run.py). Standalone: `python -m bench.bench_setups`.
"""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

REPO = Path(__file__).resolve().parent.parent
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from retarget.synthetic_hand import head_pose, synthetic_hand  # noqa: E402
from retarget.transforms import mat_to_quat, quat_from_axis_angle  # noqa: E402

Array = npt.NDArray[np.float64]
SETUPS = (
    "panda",
    "franka-allegro",
    "kinova-allegro",
    "xarm7-bimanual",
    "stretch",
    "allegro",
    "xarm7-leap",
)
IWER_POSES = REPO / "node_modules" / "iwer" / "lib" / "device" / "configs" / "hand"


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e3
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
    }


# -- hand trajectories ------------------------------------------------------------------------------
def synthetic_sequences(n: int = 90) -> dict[str, list[Array]]:
    """Curl, pinch and opposition sequences of a right hand at the origin (wrist frame = world)."""
    ramp = [0.5 - 0.5 * np.cos(2 * np.pi * k / n) for k in range(n)]
    seqs: dict[str, list[Array]] = {
        "curl": [synthetic_hand([0, 0, 0], curl=a) for a in ramp],
        "pinch": [synthetic_hand([0, 0, 0], pinch=a) for a in ramp],
    }
    for finger in ("middle", "ring"):
        seqs[f"oppose_{finger}"] = [
            synthetic_hand([0, 0, 0], pinch=a, pinch_with=finger, curl=0.3 * a) for a in ramp
        ]
    return seqs


def iwer_poses() -> dict[str, Array]:
    """IWER's shipped hand poses (relaxed, pinch, point) as (25, 7) arrays, if installed."""
    from retarget.hand import Joint

    out: dict[str, Array] = {}
    names = [j.name.lower().replace("_", "-") for j in Joint]
    for path in sorted(IWER_POSES.glob("*.js")):
        text = path.read_text()
        joints = np.zeros((25, 7))
        found = 0
        for k, name in enumerate(names):
            key = name if name in ("wrist",) or name.startswith("thumb") else None
            if key is None:  # WebXR names the fingers "index-finger-…"
                finger, rest = name.split("-", 1)
                key = f"{finger}-finger-{rest}"
            m = re.search(
                rf"['\"]?{re.escape(key)}['\"]?\s*:\s*\{{\s*offsetMatrix:\s*\[([^\]]+)\]", text
            )
            if m is None:
                break
            M = np.array([float(v) for v in m.group(1).split(",") if v.strip()]).reshape(4, 4).T
            joints[k, :3] = M[:3, 3]
            joints[k, 3:7] = mat_to_quat(M[:3, :3])
            found += 1
        if found == 25:
            out[path.stem] = joints
    return out


def _as_right_hand(joints: Array) -> Array:
    """Mirror a left hand's poses into a right hand's (x → −x), keeping the wrist frame."""
    from retarget.dexterous import fingertips_in_wrist

    local = fingertips_in_wrist(joints, "right")
    if local[4, 0] < 0:  # thumb on −X of the wrist frame: already a right hand
        return joints
    mirrored = np.zeros_like(joints)
    mirrored[:, :3] = local * np.array([-1.0, 1.0, 1.0])
    mirrored[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    return mirrored


# -- dexterous retargeting ---------------------------------------------------------------------------
def dexterous(n_repeat: int = 3) -> dict[str, Any]:
    """Our retargeting (hand only, fixed palm) vs the reference mapping: time and fingertip error."""
    import mujoco

    from retarget.baseline_allegro import ReferenceAllegroMapping, hand_basis_coords
    from retarget.dexterous import DexterousRetargeter, HandGeometry
    from retarget.hand import Joint
    from retarget.ik import ArmIK
    from robots import allegro

    model = allegro.hand_only_model()
    hand = allegro.make_hand(None)
    L = HandGeometry.measure(model, hand)
    seqs = synthetic_sequences()
    for name, pose in iwer_poses().items():
        right = _as_right_hand(pose)
        seqs[f"iwer_{name}"] = [right] * 45  # hold the shipped pose for half a second

    # The baseline's ideal thumb calibration: four poses' tips ↔ their scaled targets.
    calib = [
        synthetic_hand([0, 0, 0]),
        synthetic_hand([0, 0, 0], pinch=1.0),
        synthetic_hand([0, 0, 0], pinch=1.0, pinch_with="middle"),
        synthetic_hand([0, 0, 0], pinch=1.0, pinch_with="ring"),
    ]
    probe = DexterousRetargeter(hand, L)
    probe.observe(calib[0], 0.0)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    palm_body = f"{allegro.PREFIX}palm"
    R_pb = data.xmat[model.body(palm_body).id].reshape(3, 3)
    p_pb = data.xpos[model.body(palm_body).id]
    R_ps = data.site_xmat[model.site(hand.palm_site).id].reshape(3, 3)
    p_ps = data.site_xpos[model.site(hand.palm_site).id]

    def site_to_palm_body(v: Array) -> Array:
        return np.asarray(R_pb.T @ (p_ps + R_ps @ v - p_pb))

    human_quad = np.array([hand_basis_coords(j[:, :3])[Joint.THUMB_TIP][:2] for j in calib])
    thumb_row = hand.fingers.index("thumb")
    robot_quad = np.array([site_to_palm_body(probe.mapped_tips(j)[thumb_row])[1:3] for j in calib])
    zs = [hand_basis_coords(j[:, :3])[Joint.THUMB_TIP][2] for s in seqs.values() for j in s]
    baseline = ReferenceAllegroMapping(
        model,
        hand.joint_names,
        dict(hand.fingertip_sites)["thumb"],
        palm_body,
        human_quad,
        robot_quad,
        (float(min(zs)), float(max(zs))),
    )

    def tips_at(q: Array) -> dict[str, Array]:
        for j, v in zip(hand.joint_names, q, strict=True):
            data.qpos[model.joint(j).qposadr[0]] = v
        mujoco.mj_kinematics(model, data)
        return {
            f: R_ps.T @ (data.site_xpos[model.site(s).id] - p_ps) for f, s in hand.fingertip_sites
        }

    times: list[float] = []
    cpu_times: list[float] = []
    err_ours: dict[str, list[float]] = {}
    err_base: dict[str, list[float]] = {}
    # The same errors against the tips at one hand scale (the metric before per-finger scaling).
    glob_ours: list[float] = []
    glob_base: list[float] = []
    for name, seq in seqs.items():
        ik = ArmIK(model, [], dt=1 / 90, hands=[hand])
        dex = DexterousRetargeter(hand, L)
        dex.observe(seq[0], 0.0)
        dex.size.ready = True
        baseline.reset(np.array(hand.home_q))
        eo, eb = err_ours.setdefault(name, []), err_base.setdefault(name, [])
        for _ in range(n_repeat):
            for joints in seq:
                t0, c0 = time.perf_counter(), time.thread_time()
                targets = dex.targets(joints)
                ik.solve({}, {"right": targets})
                times.append(time.perf_counter() - t0)
                cpu_times.append(time.thread_time() - c0)
                ours = ik.finger_tasks["right"].tip_positions(ik.configuration)
                q_base = baseline(joints)
                base = tips_at(q_base)
                # Reference: the operator's fingertips mapped finger by finger (before the pinch
                # terms move them towards each other), the same for both methods.
                ref = dict(zip(hand.fingers, dex.mapped_tips(joints), strict=True))
                glob = dict(zip(hand.fingers, dex.scale * dex.human_tips(joints), strict=True))
                for f in hand.fingers:
                    eo.append(float(np.linalg.norm(ours[f] - ref[f])) * 1e3)
                    eb.append(float(np.linalg.norm(base[f] - ref[f])) * 1e3)
                    glob_ours.append(float(np.linalg.norm(ours[f] - glob[f])) * 1e3)
                    glob_base.append(float(np.linalg.norm(base[f] - glob[f])) * 1e3)

    # The same ticks again, each solved `repeats` times from the same state (the retargeter's
    # hysteresis and the IK's configuration are the same every time), taking the least CPU time:
    # the shared machine's interference only ever adds time, so this is the cost of the work.
    repeats = 5
    min_cpu: list[float] = []
    for seq in seqs.values():
        ik = ArmIK(model, [], dt=1 / 90, hands=[hand])
        dex = DexterousRetargeter(hand, L)
        dex.observe(seq[0], 0.0)
        dex.size.ready = True
        for _ in range(n_repeat):
            for joints in seq:
                q0 = ik.configuration.q.copy()
                best = np.inf
                for _ in range(repeats):
                    ik.configuration.update(q0)
                    c0 = time.thread_time()
                    ik.solve({}, {"right": dex.targets(joints)})
                    best = min(best, time.thread_time() - c0)
                min_cpu.append(best)

    def summary(errs: dict[str, list[float]]) -> dict[str, float]:
        out = {k: round(float(np.mean(v)), 1) for k, v in errs.items()}
        out["all"] = round(float(np.mean([e for v in errs.values() for e in v])), 1)
        return out

    ours_s, base_s = summary(err_ours), summary(err_base)
    return {
        "allegro_retarget_ms": _pct(times),
        "allegro_retarget_cpu_ms": _pct(cpu_times),
        "allegro_retarget_cpu_min_of_5_ms": _pct(min_cpu),
        "fingertip_error_mm_mean": {"ours": ours_s, "reference_baseline": base_s},
        "error_ratio_ours_over_baseline": round(ours_s["all"] / base_s["all"], 3),
        "error_ratio_at_hand_scale": round(float(np.mean(glob_ours) / np.mean(glob_base)), 3),
        "sequences": list(seqs),
    }


# -- the control pipeline ---------------------------------------------------------------------------
def pipeline_frame(spec: Any, k: int) -> Any:
    """Tick k's hand frame of the pipeline benchmark: the right hand on a slow loop (both hands
    on a two-armed setup), received now."""
    from server.control import ReceivedFrame
    from server.protocol import decode_frame, encode_frame

    two = len(spec.arms) == 2
    t = k / spec.control_rate_hz
    w = 2 * np.pi * 0.5 * t
    right = np.array([0.2 + 0.05 * np.sin(w), 1.2 + 0.04 * np.sin(2 * w), -0.35 - 0.05 * np.cos(w)])
    q = quat_from_axis_angle([0, 1, 0], 0.3 * np.sin(w))
    a = 0.5 - 0.5 * np.cos(w)
    rh = synthetic_hand(right, q, curl=a if spec.hands else 0.0, pinch=1 - a)
    lh = synthetic_hand(right * [-1, 1, 1], side="left") if two else None
    data = encode_frame(seq=k + 1, t_ms=t * 1e3, head=head_pose(), right_hand=rh, left_hand=lh)
    now = time.monotonic_ns()
    return ReceivedFrame(decode_frame(data), now, now)


def pipeline(setup_name: str, duration_s: float = 2.0, **settings_extra: Any) -> dict[str, Any]:
    """`ControlLoop.step` (retarget + IK + command) at the setup's rate, with the sim running
    (libero: the worker; `settings_extra` e.g. libero_task="libero_90/0")."""
    from robots.base import DriverRequest
    from robots.registry import get_setup
    from server.config import Settings
    from server.control import ControlLoop
    from server.session import Session
    from server.slots import LatestSlot
    from server.telemetry import Telemetry

    setup = get_setup(setup_name)
    settings = Settings(robot=setup_name, **settings_extra)
    robot = setup.default_robot(DriverRequest(host="", options=settings.model_dump()))
    spec = robot.spec
    session = Session()
    loop = ControlLoop(robot, session, LatestSlot(), Telemetry(), settings)
    period = 1.0 / spec.control_rate_hz

    def frame(k: int) -> Any:
        return pipeline_frame(spec, k)

    robot.start()
    try:
        session.operator_changed(True)
        session.input_seen(time.monotonic_ns())
        session.engage()
        times: list[float] = []
        cpu: list[float] = []
        n = int(duration_s * spec.control_rate_hz)
        next_t = time.perf_counter()
        for k in range(n):
            received = frame(k)
            session.input_seen(received.t_recv_ns)
            t0, c0 = time.perf_counter(), time.thread_time()
            loop.step(received, True, time.monotonic_ns())
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
    finally:
        robot.stop()
    return {
        "rate_hz": spec.control_rate_hz,
        "step_ms": _pct(times),
        # CPU time of the step's thread: what the step costs, without the waits for a core that
        # a loaded machine adds to the wall time.
        "step_cpu_ms": _pct(cpu),
        "ik_failures": loop.telemetry.ik_failures,
        "ticks": len(times),
    }


def run() -> dict[str, Any]:
    from bench import dex_goals

    return {
        "pipeline": {name: pipeline(name) for name in SETUPS},
        "dexterous": dexterous(),
        "dexterous_goals": dex_goals.run(),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
