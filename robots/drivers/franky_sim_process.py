"""franky-sim (a MuJoCo FR3 speaking the libfranka protocol) in its own process, on loopback.

Tests and `make bench` start it with `FrankySimProcess`; by hand:
`python -m robots.drivers.franky_sim_process --host 127.0.0.2` and then
`xrteach serve --robot fr3 --backend franka --robot-host 127.0.0.2`.
The server binds the libfranka ports (1337 robot, 1338 gripper) on the one loopback address it is
given, so several can run side by side on different 127.x.y.z addresses.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROBOT_PORT = 1337  # libfranka's command port


def random_loopback() -> str:
    """A 127.x.y.z address other runs on this machine are unlikely to hold."""
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    return f"127.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"


class FrankySimProcess:
    """One franky-sim server process; `start()` waits until its simulation loop runs.

    Readiness is a file the child writes once the server is bound and stepping (a probe
    connection to port 1337 would be taken by franky-sim as its one client).
    """

    def __init__(self, host: str | None = None, log_path: Path | None = None) -> None:
        self.host = host or random_loopback()
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 60.0) -> None:
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL  # noqa: SIM115
        fd, ready_name = tempfile.mkstemp(prefix="franky-sim-ready-")
        os.close(fd)
        ready = Path(ready_name)
        ready.unlink()
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "robots.drivers.franky_sim_process",
                "--host",
                self.host,
                "--ready-file",
                str(ready),
                "--parent-pid",
                str(os.getpid()),
            ],
            cwd=Path(__file__).resolve().parents[2],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"franky-sim exited with code {self.proc.returncode} while starting"
                    + (f"; see {self.log_path}" if self.log_path else "")
                )
            if ready.exists():
                ready.unlink()
                return
            time.sleep(0.05)
        self.stop()
        raise TimeoutError(
            f"franky-sim did not listen on {self.host}:{ROBOT_PORT} in {timeout_s} s"
        )

    def kill(self) -> None:
        """Kill it at once (a robot lost mid-motion)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def __enter__(self) -> FrankySimProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description="Run franky-sim (one FR3) on a loopback address")
    parser.add_argument("--host", default="127.0.0.2", help="loopback address to bind")
    parser.add_argument("--ready-file", help="written once the server is bound and stepping")
    parser.add_argument(
        "--parent-pid", type=int, default=0, help="exit when this process is gone (tests, bench)"
    )
    args = parser.parse_args()

    import signal

    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    stop = {"now": False}

    def _stop(*_: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    with MujocoSimulator() as sim:
        sim.add_robot()
        with SimulationServer(sim, hostname_candidates=[args.host]) as server:
            print(f"franky-sim: FR3 on {args.host}", flush=True)
            server.run_once(realtime=True)
            if args.ready_file:
                Path(args.ready_file).write_text("ready\n")
            ticks = 0
            while not stop["now"]:
                server.run_once(realtime=True)
                ticks += 1
                if args.parent_pid and ticks % 500 == 0 and os.getppid() != args.parent_pid:
                    break  # whoever started us is gone: never linger as an orphan


if __name__ == "__main__":
    main()
