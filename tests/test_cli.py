"""The command line: clear errors for an unknown setup and a busy port; TLS by default."""

from __future__ import annotations

import os
import re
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
    first = {line.split()[0]: line for line in r.stdout.splitlines() if not line.startswith(" ")}
    # Each setup's end effector as it is: a gripper, a hand, or one of each per arm.
    assert first["panda"].split(",")[0] == "panda            7-DoF arm + gripper"
    assert " 7-DoF arm + 16-DoF hand, 90 Hz" in first["franka-allegro"]
    assert " 2 × (7-DoF arm + gripper), 90 Hz" in first["xarm7-bimanual"]
    assert " 6-DoF arm + 16-DoF hand, 90 Hz" in first["allegro"]
    assert "gripper(s)" not in r.stdout and "90 Hz" in first["panda"]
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


def test_help_lists_every_command_and_a_missing_one_says_which_exist(tmp_path: Path) -> None:
    r = run_cli("--help", tmp=tmp_path)
    assert r.returncode == 0
    listed = re.findall(r"^    (\w+) {2,}\S.*$", r.stdout, re.MULTILINE)
    assert listed == ["serve", "robots", "episodes", "replay", "demos"], r.stdout
    for args, names in [((), listed), (("episodes",), ["list", "check", "export"])]:
        r = run_cli(*args, tmp=tmp_path)
        assert r.returncode == 2
        assert re.findall(r"^    (\w+) {2,}\S.*$", r.stderr, re.MULTILINE) == names, r.stderr
        assert r.stderr.rstrip().endswith("which command? one of those listed above")
        assert "required" not in r.stderr


def _help_entries(text: str) -> dict[str, str]:
    """`--flag`: its help text joined into one line."""
    entries: dict[str, str] = {}
    flag = ""
    for line in text.splitlines():
        m = re.match(r"^  (--[a-z0-9-]+)( [A-Z_{},a-z0-9]+)?(?:  +(.*))?$", line)
        if m:
            flag = m.group(1)
            entries[flag] = m.group(3) or ""
        elif flag and line.startswith("        "):
            entries[flag] += " " + line.strip()
    return {k: v.replace("- ", "-") for k, v in entries.items()}


def test_serve_help_shows_each_default_once_and_the_variable_in_force(tmp_path: Path) -> None:
    from server.config import Settings, default_text

    r = run_cli("serve", "--help", tmp=tmp_path)
    assert r.returncode == 0
    assert r.stdout.startswith("usage: xrteach serve [options]\n")
    entries = _help_entries(r.stdout)
    for name, field in Settings.model_fields.items():
        text = entries["--" + name.replace("_", "-")]
        assert text.count("default") <= 1 and "None" not in text, text
        if field.annotation is not bool:
            assert text.endswith(f"[default: {default_text(name)}]"), text
    assert entries["--token"].endswith("[default: a new random one each start]")
    env = {"XRTEACH_PORT": "9000", "XRTEACH_TOKEN": "secret-token", "XRTEACH_HTTP": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--help"],
        cwd=REPO, capture_output=True, text=True, timeout=60, env={**os.environ, **env},
    )  # fmt: skip
    entries = _help_entries(r.stdout)
    assert entries["--port"].endswith("[XRTEACH_PORT=9000 in force; default: 8443]")
    assert entries["--http"].endswith("[XRTEACH_HTTP=1 in force; default: off]")
    assert "secret-token" not in r.stdout and "[XRTEACH_TOKEN=*** in force;" in r.stdout


def test_every_commands_help_shows_a_default_at_most_once_and_never_none(tmp_path: Path) -> None:
    for command in (["robots"], ["episodes", "list"], ["episodes", "check"],
                    ["episodes", "export"], ["replay"], ["demos"]):  # fmt: skip
        r = run_cli(*command, "--help", tmp=tmp_path)
        assert r.returncode == 0 and r.stdout.startswith("usage: xrteach " + " ".join(command))
        for flag, text in _help_entries(r.stdout).items():
            assert text.count("default") <= 1 and "None" not in text, (command, flag, text)


def test_the_configuration_page_lists_every_setting_with_its_variable_and_default() -> None:
    from server.config import Settings, default_text, env_name

    page = (REPO / "docs" / "configuration.md").read_text()
    rows = re.findall(r"^\| `(--[a-z0-9-]+)[^`]*` \| `(\w+)` \| (.*?) \| .* \|$", page, re.M)
    documented = {flag: (var, default.replace("`", "")) for flag, var, default in rows}
    assert len(documented) == len(rows), "a flag is listed twice"
    wanted = {
        "--" + name.replace("_", "-"): (env_name(name), default_text(name))
        for name in Settings.model_fields
    }
    assert documented.keys() == wanted.keys(), (
        f"missing: {sorted(wanted.keys() - documented.keys())}, "
        f"not a setting: {sorted(documented.keys() - wanted.keys())}"
    )
    for flag, (var, default) in wanted.items():
        assert documented[flag] == (var, default), flag


def test_start_up_summary_is_a_few_lines_of_resolved_values(tmp_path: Path) -> None:
    from server.cli import summary
    from server.config import Settings

    settings = Settings(robot="panda", http=False, port=8443, stream_codec="vp8")
    lines = summary(
        settings, backend="sim", task="panda/cube_in_bowl", cert_dir=tmp_path / "cert",
        cameras=["scene"], given={"port"},
    )  # fmt: skip
    text = "\n".join(lines)
    assert len(lines) <= 7 and max(map(len, lines)) < 120, text
    assert "None" not in text and "token" not in text
    assert lines[0] == "xrteach — serving robot setup 'panda' (sim, task panda/cube_in_bowl)"
    assert "https://0.0.0.0:8443 (all IPv4 interfaces)" in lines[1]
    assert str(tmp_path / "cert") in lines[2]
    assert f"{(Path('data') / 'panda').resolve()}: 30 samples/s" in text
    assert "camera video recorded as h264 (--video-codec)" in text
    assert "streamed to the headset as vp8 (--stream-codec)" in text
    assert lines[-1].split() == ["given", "--port", "8443"]
    plain = summary(Settings(http=True, cameras="none"), backend="sim")
    assert "none (plain HTTP, --http)" in plain[2] and "http://127.0.0.1:8443" in plain[1]
    assert "cameras       none" in "\n".join(plain) and plain[-1].endswith("none (all defaults)")
