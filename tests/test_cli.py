"""The command line: clear errors for an unknown setup and a busy port; TLS by default."""

from __future__ import annotations

import socket
import ssl
import subprocess
import sys
from pathlib import Path

import httpx
from cryptography import x509

from tests.conftest import REPO, start_server, stop_server


def run_cli(*args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        env={**__import__("os").environ, "XDG_CONFIG_HOME": str(tmp)},
    )


def test_unknown_robot_lists_the_known_setups(tmp_path: Path) -> None:
    r = run_cli("serve", "--robot", "r2d2", "--http", tmp=tmp_path)
    assert r.returncode == 2
    assert "r2d2" in r.stderr and "panda" in r.stderr and "--robot" in r.stderr


def test_busy_port_names_the_port_and_the_flag(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run_cli("serve", "--http", "--host", "127.0.0.1", "--port", str(port), tmp=tmp_path)
    assert r.returncode == 2
    assert str(port) in r.stderr and "--port" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_flag_value_names_the_flag(tmp_path: Path) -> None:
    r = run_cli("serve", "--port", "99999", tmp=tmp_path)
    assert r.returncode == 2 and "--port" in r.stderr


def test_robots_lists_setups_with_dof_rate_and_cameras(tmp_path: Path) -> None:
    r = run_cli("robots", tmp=tmp_path)
    assert r.returncode == 0
    assert "panda" in r.stdout and "7 arm DoF" in r.stdout and "90 Hz" in r.stdout
    # Each setup's tasks, the default marked.
    tasks = [line.split() for line in r.stdout.splitlines() if line.startswith("    task ")]
    names = [t[1] for t in tasks]
    assert names[:2] == ["panda/cube_in_bowl", "xarm7-bimanual/handover"], names
    assert "allegro/cube_flipped" in names and "allegro/peg_lift" in names
    assert [t[1] for t in tasks if t[-1] == "(default)"] == [
        "panda/cube_in_bowl",
        "xarm7-bimanual/handover",
        "allegro/cube_flipped",
    ]


def test_unknown_task_lists_the_setups_tasks(tmp_path: Path) -> None:
    r = run_cli("serve", "--robot", "allegro", "--task", "juggle", "--http", tmp=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == (
        "xrteach: --task: setup 'allegro' has no task 'juggle'; its tasks: allegro/cube_flipped, "
        "allegro/peg_lift (the first is the default; see `xrteach robots`)"
    )
    r = run_cli("serve", "--robot", "fr3", "--task", "juggle", "--http", tmp=tmp_path)
    assert r.returncode == 2 and "'fr3' has no tasks" in r.stderr
    # The real arms have no success check: --task is for the simulation.
    r = run_cli(
        "serve", "--robot", "xarm7-bimanual", "--backend", "xarm", "--task", "handover",
        "--http", tmp=tmp_path,
    )  # fmt: skip
    assert r.returncode == 2 and "--backend sim" in r.stderr


def test_https_by_default_with_a_certificate_for_localhost(tmp_path: Path) -> None:
    srv = start_server(tmp_path, https=True)
    try:
        banner = srv.log()
        assert "adb reverse" in banner and "&emulate=1" in banner and "/docs" in banner
        assert f"?token={srv.token}" in banner
        r = httpx.get(srv.base_url + "/api/status", verify=False, timeout=5)
        assert r.status_code == 200 and r.json()["server"]["scheme"] == "https"
        host, port = srv.base_url.removeprefix("https://").split(":")
        pem = ssl.get_server_certificate((host, int(port)))
        cert = x509.load_pem_x509_certificate(pem.encode())
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert "127.0.0.1" in [str(ip) for ip in san.get_values_for_type(x509.IPAddress)]
        assert (tmp_path / "config" / "xrteach" / "cert.pem").exists()
    finally:
        stop_server(srv)
