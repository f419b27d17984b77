"""The LIBERO worker: one LIBERO task in its own process and venv (`.venv-libero`).

Run as a script by robots/libero/driver.py: `python worker.py --fd N --task SUITE/INDEX`. It
imports only the standard library, numpy, its two siblings (`wire`, `osc`, numpy-only) and
LIBERO — never anything of xrteach's venv (LIBERO's robosuite needs mujoco < 4, ours mujoco 4).

It talks over the inherited socket `--fd` (wire.py format), and steps the environment at the
control rate by itself (20 Hz): each step servos towards the newest pose target (latest wins;
targets arriving between two steps replace each other), runs `check_success()` and sends the
state back. With no target, or after `halt`, it holds the pose it measured. Messages in:
`target` (ee_pos, ee_wxyz, gripper), `halt`, `reset` (the next init state), `stop`. Out: `ready`
(once, after the environment is built and warmed up), `state` (every step), `error`.
Its prints (robosuite's warnings) go to stdout/stderr, never into the socket.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import socket
import sys
import time
import traceback
from typing import Any

import numpy as np
import osc
import wire

STANDARD_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_90", "libero_10")


def list_tasks() -> dict[str, list[dict[str, str]]]:
    from libero.libero import benchmark

    suites = benchmark.get_benchmark_dict()
    out = {}
    for suite in STANDARD_SUITES:
        b = suites[suite]()
        out[suite] = [
            {"name": b.get_task(i).name, "language": b.get_task(i).language}
            for i in range(b.n_tasks)
        ]
    return out


class Worker:
    def __init__(self, sock: socket.socket, suite: str, index: int, rate_hz: float, gain: float):
        from libero.libero import benchmark, get_libero_path
        from libero.libero.envs import OffScreenRenderEnv

        self.sock = sock
        self.rate_hz = rate_hz
        self.gain = gain
        t0 = time.monotonic()
        bench = benchmark.get_benchmark_dict()[suite]()
        task = bench.get_task(index)
        self.task = task
        self.suite, self.index = suite, index
        bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
        self.env = OffScreenRenderEnv(
            bddl_file_name=bddl,
            has_renderer=False,
            has_offscreen_renderer=False,
            use_camera_obs=False,
            control_freq=int(rate_hz),
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,  # a reset keeps the model (21 ms instead of rebuilding it)
        )
        self.init_states = bench.get_task_init_states(index)
        self.inner = self.env.env
        self.sim = self.inner.sim
        model = self.sim.model
        self.body_names = [model.body_id2name(i) or f"body{i}" for i in range(model.nbody)]
        self.joint_names = [f"robot0_joint{i}" for i in range(1, 8)]
        controller = self.inner.robots[0].controller
        self.pos_limit = float(controller.output_max[0])
        self.rot_limit = float(controller.output_max[3])
        self.create_s = time.monotonic() - t0
        self.next_init = 0
        self.episode = 0
        t1 = time.monotonic()
        self.reset()
        self.env.step(np.zeros(7))  # the first step compiles (numba): keep it out of teleop
        self.next_init = 0
        self.episode = 0
        self.reset()
        self.warmup_s = time.monotonic() - t1
        self.hold_target: tuple[np.ndarray, np.ndarray, float] | None = None

    # -- environment --------------------------------------------------------------------------
    def reset(self, init_index: int | None = None) -> None:
        """The next of the benchmark's init states (as LIBERO's evaluation cycles them)."""
        self.env.reset()
        if init_index is None:
            k = self.next_init % len(self.init_states)
            self.next_init += 1
        else:
            k = init_index % len(self.init_states)
        self.obs = self.env.set_init_state(self.init_states[k])
        self.init_index = k
        self.episode += 1
        self.steps = 0
        self.success = False
        self.success_step = -1
        self.action = np.zeros(7)
        self.action[6] = -1.0
        p, R = self.measured()
        self.target = (p, R, 0.0)  # hold here, gripper open

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(self.obs["robot0_eef_pos"], dtype=np.float64)
        x, y, z, w = np.asarray(self.obs["robot0_eef_quat"], dtype=np.float64)  # robosuite: xyzw
        return p, osc.quat_wxyz_to_mat(np.array([w, x, y, z]))

    def step(self) -> None:
        p, R = self.measured()
        p_t, R_t, closure = self.target
        self.action = osc.delta_action(
            p,
            R,
            p_t,
            R_t,
            closure,
            gain=self.gain,
            pos_limit=self.pos_limit,
            rot_limit=self.rot_limit,
        )
        self.obs, _reward, _done, _info = self.env.step(self.action)
        self.steps += 1
        if not self.success and bool(self.env.check_success()):
            self.success = True
            self.success_step = self.steps

    def replay(self, init_index: int, actions: np.ndarray) -> None:
        """Step recorded OSC actions open-loop from an init state, as fast as it goes.

        Answers `replayed` (success, success_step); then a fresh episode starts from the next
        init state. A progress message every 0.25 s keeps the server's watchdog (2 s) quiet
        however slow the steps are (a busy machine).
        """
        self.reset(init_index)
        success_step = -1
        t0 = last_progress = time.monotonic()
        for i, action in enumerate(np.asarray(actions, dtype=np.float64).reshape(-1, 7)):
            self.obs, _r, _d, _info = self.env.step(action)
            if success_step < 0 and bool(self.env.check_success()):
                success_step = i + 1
            if time.monotonic() - last_progress > 0.25:
                wire.send(self.sock, {"type": "progress", "step": i + 1})
                last_progress = time.monotonic()
        wire.send(
            self.sock,
            {
                "type": "replayed",
                "init_index": init_index,
                "steps": len(actions),
                "success": success_step > 0,
                "success_step": success_step,
                "seconds": round(time.monotonic() - t0, 3),
            },
        )
        self.reset()

    # -- messages -----------------------------------------------------------------------------
    def ready_message(self) -> dict[str, Any]:
        return {
            "type": "ready",
            "suite": self.suite,
            "index": self.index,
            "name": self.task.name,
            "language": self.task.language,
            "init_states": len(self.init_states),
            "joint_names": self.joint_names,
            "body_names": self.body_names,
            "nq": int(self.sim.model.nq),
            "control_rate_hz": self.rate_hz,
            "pos_limit": self.pos_limit,
            "rot_limit": self.rot_limit,
            "create_s": round(self.create_s, 3),
            "warmup_s": round(self.warmup_s, 3),
            "pid": os.getpid(),
            "model_xml": self.sim.model.get_xml(),  # the server renders it (cameras, twin)
        }

    def send_state(self, step_ms: float, command_seq: int) -> None:
        d = self.sim.data
        q = np.asarray(self.obs["robot0_joint_pos"], dtype=np.float64)
        dq = np.asarray(self.obs["robot0_joint_vel"], dtype=np.float64)
        x, y, z, w = np.asarray(self.obs["robot0_eef_quat"], dtype=np.float64)
        header = {
            "type": "state",
            "episode": self.episode,
            "init_index": self.init_index,
            "step": self.steps,
            "sim_time": float(d.time),
            "success": self.success,
            "success_step": self.success_step,
            "step_ms": round(step_ms, 3),
            "command_seq": command_seq,
        }
        arrays = {
            "q": q,
            "dq": dq,
            "ee_pos": np.asarray(self.obs["robot0_eef_pos"], dtype=np.float64),
            "ee_wxyz": np.array([w, x, y, z]),
            "gripper_qpos": np.asarray(self.obs["robot0_gripper_qpos"], dtype=np.float64),
            "action": self.action,
            "body_pos": np.asarray(d.body_xpos, dtype=np.float64),
            "body_wxyz": np.asarray(d.body_xquat, dtype=np.float64),
            "qpos": np.asarray(d.qpos, dtype=np.float64),
        }
        wire.send(self.sock, header, arrays)

    def handle(self, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> bool:
        """One incoming message; False to stop."""
        kind = header.get("type")
        if kind == "target":
            p = arrays["ee_pos"].astype(np.float64).reshape(3)
            R = osc.quat_wxyz_to_mat(arrays["ee_wxyz"].astype(np.float64).reshape(4))
            if np.isfinite(p).all() and np.isfinite(R).all():
                self.target = (p, R, float(header.get("gripper", 0.0)))
                self.command_seq = int(header.get("seq", 0))
        elif kind == "halt":
            p, R = self.measured()
            self.target = (p, R, self.target[2])
        elif kind == "reset":  # an init index (a seed: taken modulo their count), or the next
            index = header.get("init_index")
            self.reset(None if index is None else int(index))
        elif kind == "replay":
            self.replay(int(header.get("init_index", 0)), arrays["actions"])
        elif kind == "stop":
            return False
        else:
            wire.send(self.sock, {"type": "error", "text": f"unknown message type {kind!r}"})
        return True

    def run(self) -> None:
        wire.send(self.sock, self.ready_message())
        period = 1.0 / self.rate_hz
        self.command_seq = 0
        next_t = time.monotonic()
        while True:
            timeout = next_t - time.monotonic()
            while timeout > 0:
                readable, _, _ = select.select([self.sock], [], [], timeout)
                if readable:
                    message = wire.recv(self.sock)
                    if message is None or not self.handle(*message):
                        return
                timeout = next_t - time.monotonic()
            # Whatever else arrived is handled before the step too (latest target wins).
            while select.select([self.sock], [], [], 0)[0]:
                message = wire.recv(self.sock)
                if message is None or not self.handle(*message):
                    return
            t0 = time.perf_counter()
            self.step()
            step_ms = (time.perf_counter() - t0) * 1e3
            self.send_state(step_ms, self.command_seq)
            next_t += period
            if time.monotonic() - next_t > period:  # fell behind (busy machine): no catch-up
                next_t = time.monotonic() + period


def parse_task(text: str) -> tuple[str, int]:
    suite, _, index = text.partition("/")
    return suite, int(index)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--fd", type=int, help="inherited socket to talk over")
    parser.add_argument("--task", default="libero_goal/7", help="SUITE/INDEX")
    parser.add_argument("--rate", type=float, default=20.0, help="control rate [Hz]")
    parser.add_argument("--gain", type=float, default=1.0, help="servo gain of the OSC delta")
    parser.add_argument("--list", metavar="PATH", help="write the suites' tasks as JSON to PATH")
    args = parser.parse_args(argv)
    if args.list:
        import json

        tasks = list_tasks()
        with open(args.list, "w", encoding="utf-8") as f:
            json.dump(tasks, f, indent=1)
            f.write("\n")
        return 0
    sock = socket.socket(fileno=args.fd)
    try:
        suite, index = parse_task(args.task)
        worker = Worker(sock, suite, index, args.rate, args.gain)
        worker.run()
    except Exception as exc:
        traceback.print_exc()
        with contextlib.suppress(OSError):
            wire.send(sock, {"type": "error", "text": f"{type(exc).__name__}: {exc}"})
        return 1
    finally:
        sock.close()
    # Told to stop: nothing left to write. Skipping the interpreter's teardown (robosuite's
    # renderer, MuJoCo, EGL: seconds on a busy machine) keeps a server's stop within what a
    # user waits for.
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
