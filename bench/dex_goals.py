"""Dexterous-retargeting goals measured on every hand setup (issue 15), for tests and benchmarks.

Each setup's own kinematic model and HandSpec go through the production path (`ArmIK` with the
setup's arms and hands, `DexterousRetargeter`), one frame per control tick, the arm's end-effector
target held at its home pose. Measured:

- `open_max_flex_rad`: the largest finger flexion joint after an open, flat hand is held 1 s;
- `fist_min_closure`: the least-closed finger's flexion (sum of its flexion joints) as a fraction
  of its range (sum of upper limits), after a fist is held 1 s;
- per opposition (thumb with index, middle, ring; synthetic and IWER-derived poses):
  `gap_mm` (tip collision geometries, after the pose is held), `penetration_mm` (the deepest
  thumb–finger interpenetration on any tick of the approach and hold) and `contact_offset_mm`
  (robot contact point — the midpoint of the two pads — to the scaled human pinch point, the
  midpoint of the operator's two tips times the hand scale, palm frame), and
  `reachable_offset_mm`, the least offset any sampled hand configuration whose tips touch has,
  and `mapped_offset_mm`, the contact's distance from that nearest sampled touching contact (the
  scaled human pinch point mapped onto the robot's reachable contacts);
- `rest_max_step_rad`, `rest_chatter`: the largest per-frame joint change over 4 s of a held pose
  (after 1 s to settle), and how many frames moved any joint by more than 0.002 rad; and the
  deepest thumb–finger interpenetration at the end of the hold (the poses follow each other on
  one rig, so a fist → pinch sweep is in it);
- over a family of operators (`Operator`: hand scale 0.85–1.15 stratified in quarters, per-finger
  curl noise ±0.08 (a fist only tighter than the synthetic loose one), the wrist and the arm's
  target turned 5–20°, drawn from seeds; `HELD_OUT_SEEDS` were never looked at while tuning),
  each with its own hand size measured: a fist held 4 s (largest per-tick step, closure, the
  thumb's clearance from the rest of the hand) and the thumb meeting index, middle and ring
  (gap, penetration) — `family`; and the fist on the simulated robot through the server's
  control loop, its measured joints — `sim_fist`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

REPO = Path(__file__).resolve().parent.parent
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)

from bench import bench_setups  # noqa: E402
from retarget.dexterous import DexterousRetargeter  # noqa: E402
from retarget.hand import Joint  # noqa: E402
from retarget.hand_geometry import HandGeometry, finger_bodies, fingertips_in_wrist  # noqa: E402
from retarget.ik import ArmIK  # noqa: E402
from retarget.synthetic_hand import synthetic_hand  # noqa: E402
from retarget.transforms import quat_to_mat  # noqa: E402
from robots.spec import HandSpec, RobotSpec  # noqa: E402

Array = npt.NDArray[np.float64]
HAND_SETUPS = ("allegro", "franka-allegro", "kinova-allegro", "xarm7-leap")
REST_STEP = 0.002  # [rad] per frame
TIP_ROWS = {"index": 9, "middle": 14, "ring": 19}
# The pose family (`Operator`): seeds looked at while tuning the hands, and seeds that never were
# (the tests and the benchmark report these).
TUNING_SEEDS = tuple(range(8))
HELD_OUT_SEEDS = tuple(range(1000, 1008))
SCALE_RANGE = (0.85, 1.15)  # operator hand size / the synthetic hand's (19 cm wrist → middle tip)
CURL_NOISE = 0.08  # ± per finger, on a curl of 0 (open) … 1 (the synthetic fist)
WRIST_DEG = 20.0  # [deg] the operator's wrist (and the arm's target) rotated up to this


def iwer_poses() -> dict[str, Array]:
    """IWER's shipped hand poses (relaxed, pinch, point) as (25, 7) right-hand arrays."""
    return {name: as_right_hand(joints) for name, joints in bench_setups.iwer_poses().items()}


def as_right_hand(joints: Array) -> Array:
    """The pose in its own wrist frame (identity wrist at the origin), mirrored into a right hand."""
    local = fingertips_in_wrist(joints, "right")
    if local[Joint.THUMB_TIP, 0] > 0:  # thumb on +X of the wrist frame: a left hand
        local = local * np.array([-1.0, 1.0, 1.0])
    out = np.zeros_like(joints)
    out[:, :3] = local
    out[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    return out


def iwer_opposition(finger: str) -> Array | None:
    """IWER's pinch pose (thumb on index); for middle/ring its relaxed pose with the thumb tip and
    that fingertip brought to 5 mm apart, as `synthetic_hand(pinch=1)` does."""
    poses = iwer_poses()
    if finger == "index":
        return poses.get("pinch")
    if "relaxed" not in poses:
        return None
    j = poses["relaxed"].copy()
    t, f = j[Joint.THUMB_TIP, :3].copy(), j[TIP_ROWS[finger], :3].copy()
    gap = f - t
    closing = (1.0 - 0.005 / np.linalg.norm(gap)) / 2.0
    j[Joint.THUMB_TIP, :3] = t + closing * gap
    j[TIP_ROWS[finger], :3] = f - closing * gap
    return j


@dataclass
class Rig:
    """One setup's IK problem and retargeter, ticked with operator hand poses."""

    spec: RobotSpec
    hand: HandSpec
    ik: ArmIK
    dex: DexterousRetargeter
    home_targets: dict[str, tuple[Array, Array]]

    @classmethod
    def build(cls, spec: RobotSpec, operator: Operator | None = None) -> Rig:
        """`operator`: its hand size is measured (its open hand) and the arms' targets are their
        home poses turned by its wrist rotation; None: the synthetic hand, home targets."""
        model = spec.kinematic_model()
        hand = spec.hands[0]
        ik = ArmIK(
            model,
            spec.arms,
            dt=1.0 / spec.control_rate_hz,
            hands=spec.hands,
            collision_pairs=spec.collision_pairs,
            collision_min_distance=spec.collision_min_distance,
            collision_margins=spec.collision_margins,
        )
        dex = DexterousRetargeter(hand, HandGeometry.measure(model, hand))
        dex.observe(synthetic_hand([0, 0, 0]), 0.0)
        dex.size.ready = True
        targets = {a.name: ik.ee_pose(a.name) for a in spec.arms}
        if operator is not None:
            dex.size.set_from(operator.open())
            R = quat_to_mat(operator.wrist)
            targets = {name: (p, Rh @ R) for name, (p, Rh) in targets.items()}
        return cls(spec, hand, ik, dex, targets)

    @property
    def model(self) -> mujoco.MjModel:
        return self.ik.model

    def tick(self, joints: Array) -> Array:
        self.ik.solve(self.home_targets, {self.hand.name: self.dex.targets(joints)})
        return self.ik.hand_q()[self.hand.name]

    def joint_index(self, name: str) -> int:
        return self.hand.joint_names.index(name)

    def palm_frame(self) -> tuple[Array, Array]:
        d = self.ik.configuration.data
        sid = self.model.site(self.hand.palm_site).id
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()

    def tip_geoms(self, finger: str, *, whole: bool = False) -> list[int]:
        """Collision geoms of a finger's tip body (`whole`: every body from the tip up to, not
        including, the palm)."""
        m = self.model
        body = int(m.site_bodyid[m.site(dict(self.hand.fingertip_sites)[finger]).id])
        palm = int(m.site_bodyid[m.site(self.hand.palm_site).id])
        bodies = [body]
        if whole:
            b = int(m.body_parentid[body])
            while b not in (palm, 0):
                bodies.append(b)
                b = int(m.body_parentid[b])
            bodies = bodies[:3]  # tip, distal, medial: what can meet the other finger
        return [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] in bodies and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]

    def distance(self, a: list[int], b: list[int]) -> float:
        d = self.ik.configuration.data
        return min(
            float(mujoco.mj_geomDistance(self.model, d, ga, gb, 0.1, None)) for ga in a for gb in b
        )


def thumb_clearance(rig: Rig) -> float:
    """The least distance [m] between the thumb's last three links and any other link of the hand
    (every finger link, the palm): below 0 the IK holds the thumb inside the hand, where the
    simulated hand, held apart by contact, chatters."""
    m = rig.model
    thumb = finger_bodies(m, rig.hand, "thumb")
    others = [b for f in rig.hand.fingers if f != "thumb" for b in finger_bodies(m, rig.hand, f)]
    others.append(int(m.site_bodyid[m.site(rig.hand.palm_site).id]))

    def geoms(bodies: list[int]) -> list[int]:
        return [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] in bodies and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]

    return rig.distance(geoms(thumb[:3]), geoms(others))


def _flexion(rig: Rig, q: Array) -> dict[str, float]:
    """Per finger: summed flexion / summed upper limits."""
    out = {}
    for finger, joints in rig.hand.flexion_joints:
        idx = [rig.joint_index(j) for j in joints]
        hi = [rig.model.jnt_range[rig.model.joint(j).id][1] for j in joints]
        out[finger] = float(np.sum(q[idx]) / np.sum(hi))
    return out


def _hold(rig: Rig, joints: Array, ticks: int) -> list[Array]:
    return [rig.tick(joints) for _ in range(ticks)]


def open_and_fist(rig: Rig) -> dict[str, float]:
    rate = int(rig.spec.control_rate_hz)
    q_open = _hold(rig, synthetic_hand([0, 0, 0]), rate)[-1]
    flex = [q_open[rig.joint_index(j)] for _, js in rig.hand.flexion_joints for j in js]
    q_fist = _hold(rig, synthetic_hand([0, 0, 0], curl=1.0), rate)[-1]
    closure = _flexion(rig, q_fist)
    return {
        "open_max_flex_rad": round(float(np.max(np.abs(flex))), 3),
        "fist_min_closure": round(min(closure.values()), 3),
        "fist_thumb_clearance_mm": round(thumb_clearance(rig) * 1e3, 2),
    }


def opposition(
    rig: Rig, pose: Array, finger: str, open_hand: Array | None = None
) -> dict[str, Any]:
    """Approach the pose from an open hand (1/2 s), hold it (1 s); tips gap, depth, offset.
    `open_hand`: the same operator's, with the pose's wrist (None: the synthetic one)."""
    rate = int(rig.spec.control_rate_hz)
    open_hand = synthetic_hand([0, 0, 0]) if open_hand is None else open_hand
    _hold(rig, open_hand, rate // 2)
    thumb_tip, finger_tip = rig.tip_geoms("thumb"), rig.tip_geoms(finger)
    thumb_all, finger_all = rig.tip_geoms("thumb", whole=True), rig.tip_geoms(finger, whole=True)
    depth = 0.0
    n = rate // 2
    for k in range(n + rate):
        a = min(1.0, (k + 1) / n)
        frame = open_hand.copy()
        frame[:, :3] = (1 - a) * open_hand[:, :3] + a * pose[:, :3]
        rig.tick(frame)
        depth = max(depth, -rig.distance(thumb_all, finger_all))
    gap = rig.distance(thumb_tip, finger_tip)
    tips = rig.ik.finger_tasks[rig.hand.name].tip_positions(rig.ik.configuration)
    contact = 0.5 * (tips["thumb"] + tips[finger])
    local = fingertips_in_wrist(pose, "right")
    human = 0.5 * (local[Joint.THUMB_TIP] + local[TIP_ROWS[finger]]) * rig.dex.scale
    return {
        "gap_mm": round(gap * 1e3, 2),
        "penetration_mm": round(max(depth, 0.0) * 1e3, 2),
        "contact_offset_mm": round(float(np.linalg.norm(contact - human)) * 1e3, 1),
        "contact_mm": [round(float(x) * 1e3, 2) for x in contact],  # palm frame
    }


def reachable_contact_bound(
    rig: Rig, pose: Array, finger: str, samples: int = 20000, meet_m: float = 0.005
) -> float:
    """The least `contact_offset_mm` any hand configuration can have [mm]: over `samples` random
    joint configurations (fixed seed) whose thumb and finger tips are −1 mm … `meet_m` apart, the
    pad midpoint nearest the scaled human pinch point. A lower bound on what any retargeter can
    reach (up to sampling), for the contact goal's test."""
    return reachable_contact(rig, pose, finger, samples, meet_m)[0]


def reachable_contact(
    rig: Rig, pose: Array, finger: str, samples: int = 20000, meet_m: float = 0.005
) -> tuple[float, Array]:
    """(`reachable_contact_bound` [mm], that nearest sampled contact point [m], palm frame): the
    scaled human pinch point mapped onto the robot's sampled touching contacts."""
    m = rig.model
    d = mujoco.MjData(m)
    d.qpos[:] = rig.ik.configuration.q
    adr = [int(m.joint(j).qposadr[0]) for j in rig.hand.joint_names]
    lo, hi = m.jnt_range[[m.joint(j).id for j in rig.hand.joint_names]].T
    sites = dict(rig.hand.fingertip_sites)
    s_t, s_f = m.site(sites["thumb"]).id, m.site(sites[finger]).id
    palm = m.site(rig.hand.palm_site).id
    g_t, g_f = rig.tip_geoms("thumb"), rig.tip_geoms(finger)
    local = fingertips_in_wrist(pose, "right")
    human = 0.5 * (local[Joint.THUMB_TIP] + local[TIP_ROWS[finger]]) * rig.dex.scale
    rng = np.random.default_rng(0)
    best, point = np.inf, np.full(3, np.nan)
    for q in rng.uniform(lo, hi, size=(samples, len(adr))):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        gap = min(mujoco.mj_geomDistance(m, d, a, b, 0.05, None) for a in g_t for b in g_f)
        if not -0.001 <= gap <= meet_m:  # touching, not through each other
            continue
        R = d.site_xmat[palm].reshape(3, 3)
        contact = (0.5 * (d.site_xpos[s_t] + d.site_xpos[s_f]) - d.site_xpos[palm]) @ R
        offset = float(np.linalg.norm(contact - human))
        if offset < best:
            best, point = offset, contact
    return round(best * 1e3, 1), point


def rest(rig: Rig, pose: Array, settle_s: float = 1.0) -> dict[str, float]:
    """Settle `settle_s` on the pose, then hold it 4 s: the largest per-frame joint change."""
    rate = int(rig.spec.control_rate_hz)
    _hold(rig, pose, int(settle_s * rate))
    qs = np.array(_hold(rig, pose, 4 * rate))
    steps = np.abs(np.diff(qs, axis=0)).max(axis=1)
    thumb = rig.tip_geoms("thumb", whole=True)
    depth = max(
        -rig.distance(thumb, rig.tip_geoms(f, whole=True)) for f in rig.hand.fingers if f != "thumb"
    )
    return {
        "max_step_rad": round(float(steps.max()), 5),
        "chatter_frames": int((steps > REST_STEP).sum()),
        # The deepest thumb–finger interpenetration at the end of the hold [mm] (0: apart).
        "penetration_mm": round(max(depth, 0.0) * 1e3, 2),
    }


def rest_poses() -> dict[str, Array]:
    poses = {
        "open": synthetic_hand([0, 0, 0]),
        "fist": synthetic_hand([0, 0, 0], curl=1.0),
    }
    for finger in TIP_ROWS:
        poses[f"pinch_{finger}"] = synthetic_hand([0, 0, 0], pinch=1.0, pinch_with=finger, curl=0.3)
    for name, pose in iwer_poses().items():
        poses[f"iwer_{name}"] = pose
    return poses


def opposition_poses() -> dict[str, tuple[str, Array]]:
    out: dict[str, tuple[str, Array]] = {}
    for finger in TIP_ROWS:
        out[f"synthetic_{finger}"] = (
            finger,
            synthetic_hand([0, 0, 0], pinch=1.0, pinch_with=finger, curl=0.3),
        )
        iwer = iwer_opposition(finger)
        if iwer is not None:
            out[f"iwer_{finger}"] = (finger, iwer)
    return out


def measure(setup: str) -> dict[str, Any]:
    from robots.registry import get_setup

    spec = get_setup(setup).spec
    out: dict[str, Any] = open_and_fist(Rig.build(spec))
    out["opposition"] = {
        name: opposition(Rig.build(spec), pose, finger)
        for name, (finger, pose) in opposition_poses().items()
    }
    bound_rig = Rig.build(spec)
    for name, (finger, pose) in opposition_poses().items():
        o = out["opposition"][name]
        o["reachable_offset_mm"], point = reachable_contact(bound_rig, pose, finger)
        # The contact vs the human pinch point mapped onto the robot's reachable contacts.
        o["mapped_offset_mm"] = round(
            float(np.linalg.norm(np.array(o["contact_mm"]) - point * 1e3)), 1
        )
    rig = Rig.build(spec)
    out["rest"] = {name: rest(rig, pose) for name, pose in rest_poses().items()}
    return out


@dataclass(frozen=True)
class Operator:
    """One operator of the pose family: hand size, per-finger curl offsets, wrist pose."""

    seed: int
    scale: float
    curl_noise: dict[str, float]  # finger → added to the pose's curl
    wrist: Array  # wxyz: a rotation of up to WRIST_DEG about a random axis
    position: Array  # [m] the wrist, somewhere in front of the operator

    @classmethod
    def draw(cls, seed: int) -> Operator:
        rng = np.random.default_rng(seed)
        # Stratified: seeds k … k+3 fall in the four quarters of the size range, so any four
        # consecutive seeds hold a small, two middling and a large hand.
        lo, hi = SCALE_RANGE
        scale = float(lo + (seed % 4 + rng.uniform()) / 4 * (hi - lo))
        noise = {f: float(rng.uniform(-CURL_NOISE, CURL_NOISE)) for f in (*TIP_ROWS, "pinky")}
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.radians(rng.choice([-1.0, 1.0]) * rng.uniform(WRIST_DEG / 4, WRIST_DEG))
        wrist = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
        position = np.array([0.2, 1.2, -0.35]) + rng.uniform(-0.1, 0.1, size=3)
        return cls(seed, scale, noise, wrist, position)

    def pose(
        self, curl: float, *, pinch: float = 0.0, pinch_with: str = "index", tighter: bool = False
    ) -> Array:
        """The fingers at `curl` plus this operator's noise (`tighter`: its size only, so the
        curl is never below `curl`)."""
        curls = {f: max(0.0, curl + (abs(n) if tighter else n)) for f, n in self.curl_noise.items()}
        return synthetic_hand(
            self.position,
            self.wrist,
            pinch=pinch,
            pinch_with=pinch_with,
            scale=self.scale,
            curls=curls,
        )

    def open(self) -> Array:
        return self.pose(0.0)

    def fist(self) -> Array:
        """The synthetic fist (curl 1) is already a loose one: the family's are as tight or
        tighter (up to 1 + CURL_NOISE)."""
        return self.pose(1.0, tighter=True)

    def opposition(self, finger: str) -> Array:
        """The thumb tip and `finger`'s 5 mm apart, the fingers curled 0.3 (as the goals')."""
        return self.pose(0.3, pinch=1.0, pinch_with=finger)


def family_member(setup: str, seed: int) -> dict[str, Any]:
    """One operator on one setup: its fist held (1 s to settle, 4 s measured) and closure, then
    each thumb–finger opposition from an open hand (`opposition`), on one rig."""
    from robots.registry import get_setup

    op = Operator.draw(seed)
    rig = Rig.build(get_setup(setup).spec, op)
    held = rest(rig, op.fist())
    closure = _flexion(rig, rig.ik.hand_q()[rig.hand.name])
    out: dict[str, Any] = {
        "scale": round(op.scale, 3),
        "fist_max_step_rad": held["max_step_rad"],
        "fist_chatter_frames": held["chatter_frames"],
        "fist_min_closure": round(min(closure.values()), 3),
        "fist_thumb_clearance_mm": round(thumb_clearance(rig) * 1e3, 2),
    }
    for finger in TIP_ROWS:
        o = opposition(rig, op.opposition(finger), finger, op.open())
        out[f"{finger}_gap_mm"] = o["gap_mm"]
        out[f"{finger}_penetration_mm"] = o["penetration_mm"]
    return out


def family(setup: str, seeds: tuple[int, ...] = HELD_OUT_SEEDS) -> dict[str, Any]:
    """The pose family's goals on one setup: per seed, and the worst over the seeds."""
    members = {str(seed): family_member(setup, seed) for seed in seeds}
    rows = list(members.values())
    gaps = [r[f"{f}_gap_mm"] for r in rows for f in TIP_ROWS]
    return {
        "seeds": list(seeds),
        "fist_max_step_rad": max(r["fist_max_step_rad"] for r in rows),
        "fist_chatter_frames": sum(r["fist_chatter_frames"] for r in rows),
        "fist_min_closure": min(r["fist_min_closure"] for r in rows),
        "fist_thumb_clearance_mm": min(r["fist_thumb_clearance_mm"] for r in rows),
        "gap_mm": [min(gaps), max(gaps)],
        "penetration_mm": max(r[f"{f}_penetration_mm"] for r in rows for f in TIP_ROWS),
        "members": members,
    }


def sim_fist(setup: str, seed: int | None = None, hold_s: float = 4.0) -> dict[str, Any]:
    """The fist on the simulated robot through the server's `ControlLoop` (in this process, the
    physics thread running, one frame a control tick at the setup's rate): curled over 1 s,
    settled 1 s, then held `hold_s`; the largest per-tick change of a *measured* hand joint (what
    `/api/status` reports), the ticks above REST_STEP, and the commanded one's."""
    import time

    from robots.base import DriverRequest
    from robots.registry import get_setup
    from server.config import Settings
    from server.control import ControlLoop, ReceivedFrame
    from server.protocol import decode_frame, encode_frame
    from server.session import Session
    from server.slots import LatestSlot
    from server.telemetry import Telemetry

    op = Operator.draw(seed) if seed is not None else None
    settings = Settings(robot=setup)
    robot = get_setup(setup).default_robot(DriverRequest(host="", options=settings.model_dump()))
    spec = robot.spec
    session = Session()
    loop = ControlLoop(robot, session, LatestSlot(), Telemetry(), settings)
    rate = spec.control_rate_hz
    n_hand = sum(len(h.joint_names) for h in spec.hands)
    fist = op.fist() if op is not None else synthetic_hand([0.2, 1.2, -0.35], curl=1.0)
    open_hand = op.open() if op is not None else synthetic_hand([0.2, 1.2, -0.35])
    measured, commanded = [], []
    robot.start()
    try:
        session.operator_changed(True)
        session.input_seen(time.monotonic_ns())
        session.engage()
        next_t = time.perf_counter()
        for k in range(int((2.0 + hold_s) * rate)):
            a = min(1.0, k / rate)
            joints = open_hand.copy()
            joints[:, :3] = (1 - a) * open_hand[:, :3] + a * fist[:, :3]
            data = encode_frame(seq=k + 1, t_ms=k / rate * 1e3, right_hand=joints)
            now = time.monotonic_ns()
            session.input_seen(now)
            loop.step(ReceivedFrame(decode_frame(data), now, now), True, time.monotonic_ns())
            if k >= 2 * rate:
                measured.append(robot.state().q[-n_hand:].copy())
                assert loop.last_command is not None
                commanded.append(np.concatenate(list(loop.last_command.hand_q.values())))
            next_t += 1.0 / rate
            time.sleep(max(0.0, next_t - time.perf_counter()))
    finally:
        robot.stop()
    steps = np.abs(np.diff(np.array(measured), axis=0)).max(axis=1)
    cmd_steps = np.abs(np.diff(np.array(commanded), axis=0)).max(axis=1)
    return {
        "engaged": session.state.name == "ENGAGED",
        "max_step_rad": round(float(steps.max()), 5),
        "chatter_ticks": int((steps > REST_STEP).sum()),
        "commanded_max_step_rad": round(float(cmd_steps.max()), 5),
    }


def run() -> dict[str, Any]:
    out = {setup: measure(setup) for setup in HAND_SETUPS}
    for setup in HAND_SETUPS:
        out[setup]["family"] = family(setup)
        out[setup]["sim_fist"] = sim_fist(setup)
    return out


if __name__ == "__main__":
    import json
    import sys

    args = sys.argv[1:]
    if args[:1] == ["family"]:  # python -m bench.dex_goals family [tuning|held-out] [setup …]
        seeds = TUNING_SEEDS if args[1:2] == ["tuning"] else HELD_OUT_SEEDS
        names = [a for a in args[1:] if a not in ("tuning", "held-out")] or list(HAND_SETUPS)
        print(json.dumps({s: family(s, seeds) for s in names}, indent=1))
    else:
        names = args or list(HAND_SETUPS)
        print(json.dumps({s: measure(s) for s in names}, indent=1))
