"""Files are data, never commands: crafted datasets delete nothing outside, crash nothing, and
every problem is one line naming the file and the fix (Dataset.open, `xrteach episodes`, `replay`,
`serve`). Task names with control characters are refused at the API and printed escaped."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from websockets.sync.client import connect

from robots.registry import get_setup
from server.cli import main
from server.recording.check import check_dataset
from server.recording.dataset import Dataset
from server.recording.features import VideoOptions, build_features
from server.recording.layout import EPISODES_PATH, INFO_PATH, TASKS_PATH
from tests.conftest import REPO, start_server
from tests.tools.client import recv_json

FPS = 30


def _dataset(root: Path, fps: int = FPS) -> Dataset:
    spec = get_setup("panda").spec
    return Dataset(
        root,
        features=build_features(spec, {}, fps, VideoOptions()),
        fps=fps,
        robot_type="panda",
    )


def make_dataset(root: Path, tasks: tuple[str, ...] = ("one", "two")) -> Path:
    """A real dataset written by xrteach's own writer: one short episode per task."""
    ds = _dataset(root)
    ds.open()
    for task in tasks:
        writer = ds.begin(task)
        for _ in range(5):
            writer.add({"observation.state": 0.0}, {})
        assert ds.commit(writer) is not None
    assert check_dataset(root) == []
    return root


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# -- recovery deletes only what xrteach made ----------------------------------------------------------
def test_a_staging_symlink_to_the_parent_deletes_nothing(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    sibling = make_dataset(tmp_path / "sibling")
    (tmp_path / "episode-000002").mkdir()  # would match xrteach's own staging names
    (tmp_path / "episode-000002" / "keep.txt").write_text("not yours")
    (ds / ".staging").symlink_to("..")
    reopened = _dataset(ds)
    assert reopened.open() == []
    assert reopened.mismatch is not None and ".staging is a symlink" in reopened.mismatch
    assert "remove it" in reopened.mismatch
    assert (tmp_path / "episode-000002" / "keep.txt").read_text() == "not yours"
    assert check_dataset(sibling) == []  # the sibling dataset is whole
    assert (ds / "meta" / "info.json").exists()
    assert any("symlink" in p for p in check_dataset(ds))


def test_only_xrteachs_own_staging_folders_are_touched(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("x")
    staging = ds / ".staging"
    staging.mkdir()
    (staging / "notes").mkdir()  # not a name xrteach uses
    (staging / "episode-000009").symlink_to(outside)  # a symlink with xrteach's name
    (staging / "episode-000005").mkdir()  # xrteach's name, no manifest: unusable, removed
    (staging / "episode-000003").mkdir()  # a manifest without episode_index
    (staging / "episode-000003" / "episode.json").write_text(json.dumps({"task": "t"}))
    reopened = _dataset(ds)
    lines = reopened.open()
    assert reopened.mismatch is None, reopened.mismatch
    assert (outside / "precious.txt").exists() and (staging / "episode-000009").is_symlink()
    assert (staging / "notes").is_dir()
    assert not (staging / "episode-000005").exists()
    assert not (staging / "episode-000003").exists()
    text = "\n".join(lines)
    assert "notes in .staging is not xrteach's: left alone" in text
    assert "episode-000009 in .staging is not xrteach's: left alone" in text
    assert "unusable staging folder episode-000005: removed" in text
    assert "unusable staging folder episode-000003: removed" in text
    assert reopened.total_episodes == 2


def test_a_failed_removal_is_not_reported_as_removed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ds = make_dataset(tmp_path / "ds")
    (ds / ".staging" / "episode-000005").mkdir(parents=True)

    def refuse(path: object, *a: object, **k: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(shutil, "rmtree", refuse)  # root ignores file modes: fail it here
    lines = _dataset(ds).open()
    assert lines == ["unusable staging folder episode-000005: NOT removed (see above)"]


# -- malformed datasets: one line, naming the file ------------------------------------------------------
def _info(ds: Path) -> dict:
    return json.loads((ds / INFO_PATH).read_text())


def _set_info(ds: Path, **changes: object) -> None:
    info = _info(ds)
    info.update(changes)
    (ds / INFO_PATH).write_text(json.dumps(info))


def _replace(ds: Path, relative: str, data: bytes | None = None, link: str | None = None) -> None:
    path = ds / relative
    path.unlink()
    if link is not None:
        path.symlink_to(link)
    else:
        path.write_bytes(data or b"")


CASES: dict[str, tuple[Callable[[Path], None], str]] = {
    "info not JSON": (lambda ds: _replace(ds, INFO_PATH, b"{not json"), "not valid JSON"),
    "info a list": (lambda ds: _replace(ds, INFO_PATH, b"[1, 2]"), "must hold a JSON object"),
    "info not UTF-8": (lambda ds: _replace(ds, INFO_PATH, b"\xff\xfe{}"), "not UTF-8"),
    "info -> /etc/passwd": (
        lambda ds: _replace(ds, INFO_PATH, link="/etc/passwd"),
        "points outside the dataset",
    ),
    "fps 0": (lambda ds: _set_info(ds, fps=0), "fps must be an integer from 1 to 1000"),
    "fps a string": (lambda ds: _set_info(ds, fps="30"), "fps must be an integer"),
    "fps 30.5": (lambda ds: _set_info(ds, fps=30.5), "fps must be an integer"),
    "fps true": (lambda ds: _set_info(ds, fps=True), "fps must be an integer"),
    "features missing": (lambda ds: _set_info(ds, features=None), "features must be an object"),
    "feature shape bad": (
        lambda ds: _set_info(ds, features={"x": {"dtype": "float32", "shape": [-1]}}),
        "feature 'x' needs a dtype string and a shape",
    ),
    "data_path attribute access": (
        lambda ds: _set_info(ds, data_path="{chunk_index.__class__.__mro__}"),
        "data_path may use only {chunk_index}, {file_index}",
    ),
    "data_path indexing": (
        lambda ds: _set_info(ds, data_path="{file_index[0]}"),
        "data_path may use only",
    ),
    "data_path conversion": (
        lambda ds: _set_info(ds, data_path="{file_index!r}.parquet"),
        "data_path may use only",
    ),
    "data_path out": (
        lambda ds: _set_info(ds, data_path="../../x/{chunk_index}.parquet"),
        "data_path leaves the dataset",
    ),
    "data_path absolute": (
        lambda ds: _set_info(ds, data_path="/etc/{chunk_index}"),
        "data_path leaves the dataset",
    ),
    "episodes garbage": (
        lambda ds: _replace(ds, EPISODES_PATH, b"PAR1 garbage PAR1"),
        "not a readable parquet file",
    ),
    "episodes -> /etc/passwd": (
        lambda ds: _replace(ds, EPISODES_PATH, link="/etc/passwd"),
        "points outside the dataset",
    ),
    "episodes wrong schema": (
        lambda ds: pq.write_table(pa.table({"x": [1, 2]}), ds / EPISODES_PATH),
        "lacks the columns episode_index",
    ),
    "episodes index a string": (
        lambda ds: pq.write_table(
            pq.read_table(ds / EPISODES_PATH).set_column(0, "episode_index", pa.array(["0", "1"])),
            ds / EPISODES_PATH,
        ),
        "column 'episode_index' must hold integers",
    ),
    "tasks garbage": (
        lambda ds: _replace(ds, TASKS_PATH, b"\x00" * 64),
        "not a readable parquet file",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_dataset_is_one_line_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    ds = make_dataset(tmp_path / "ds")
    damage, expected = CASES[case]
    damage(ds)
    opened = _dataset(ds)
    assert opened.open() == []
    assert opened.mismatch is not None and expected in opened.mismatch, opened.mismatch
    assert str(ds) in opened.mismatch and "\n" not in opened.mismatch
    assert opened.episodes() == []  # nothing half-read is served
    problems = check_dataset(ds)
    assert any(expected in p for p in problems), problems
    for argv in (
        ("episodes", "list", str(ds)),
        ("episodes", "check", str(ds)),
        ("replay", str(ds), "--episode", "0"),
    ):
        code, out, err = run_cli(capsys, *argv)
        assert "Traceback" not in out + err
        if case.startswith("tasks") and argv[1] != "check":  # list and replay skip tasks.parquet
            assert code == 0, (argv, out, err)
            continue
        assert code in (1, 2), (argv, out, err)
        assert expected in out + err, (argv, out, err)


def test_damaged_episode_files_are_reported_not_raised(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = make_dataset(tmp_path / "ds")
    (ds / "data/chunk-000/file-000.parquet").write_bytes(b"garbage")
    (ds / "data/chunk-000/file-001.parquet").unlink()
    (ds / "data/chunk-000/file-001.parquet").symlink_to("/etc/passwd")
    problems = check_dataset(ds)
    assert any(p.startswith("episode 0: cannot be read") for p in problems), problems
    assert any(p.startswith("episode 1:") and "points outside" in p for p in problems), problems
    for episode, expected in (("0", "cannot be replayed"), ("1", "points outside the dataset")):
        code, _, err = run_cli(capsys, "replay", str(ds), "--episode", episode)
        assert code == 2 and expected in err and "Traceback" not in err, err
    assert run_cli(capsys, "episodes", "list", str(ds))[0] == 0  # the metadata is still fine


def test_a_crafted_staging_manifest_does_not_stop_the_cli_process(tmp_path: Path) -> None:
    """A real `xrteach episodes check` process (no segfault, no traceback) on a crafted folder."""
    ds = make_dataset(tmp_path / "ds")
    (ds / ".staging" / "episode-000002").mkdir(parents=True)
    (ds / ".staging" / "episode-000002" / "episode.json").write_text('{"episode_index": "x"}')
    _set_info(ds, fps=0)
    result = subprocess.run(
        [sys.executable, "-m", "server.cli", "episodes", "check", str(ds)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1, result
    assert "fps must be an integer from 1 to 1000" in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


# -- serve with a crafted dataset; task names ----------------------------------------------------------
def test_serve_with_a_broken_dataset_keeps_running_and_answers_json(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    _replace(ds, INFO_PATH, b'{"fps": "thirty"')
    srv = start_server(tmp_path, "--dataset", str(ds))
    try:
        r = srv.get("/api/episodes")
        assert r.status_code == 200 and r.json()["episodes"] == []
        assert "info.json is not valid JSON" in r.json()["dataset_error"]
        r = srv.post("/api/recording/start", {"task": "t"})
        assert r.status_code == 409 and "info.json" in r.json()["error"]["message"]
        assert srv.get("/api/episodes/0").json()["error"]["code"] == "not_found"
        log = srv.log()
        assert "Traceback" not in log and "info.json is not valid JSON" in log
    finally:
        srv.stop()


@pytest.mark.parametrize("task", ["nul\x00here", "two\nlines", "esc \x1b[31mred", "rtl \u202etxt"])
def test_task_names_with_control_characters_are_refused(tmp_path: Path, task: str) -> None:
    from server.recording.recorder import RecordingError

    with pytest.raises(RecordingError) as exc:
        _recorder(tmp_path).start(task)
    assert exc.value.status == 422 and "control characters (U+" in exc.value.message


def _recorder(tmp_path: Path):  # type: ignore[no-untyped-def]
    from server.config import Settings
    from server.runtime import Runtime

    return Runtime(
        Settings(dataset=tmp_path / "rt", cameras="none", no_dashboard=True, core="thread")
    ).recorder


def test_control_characters_in_tasks_get_422_over_rest_and_an_error_on_the_socket(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    srv = start_server(tmp_path)
    try:
        for task in ("a\x00b", "a\nb", "\x1b]0;pwned\x07"):
            r = srv.post("/api/recording/start", {"task": task})
            assert r.status_code == 422 and r.json()["error"]["code"] == "bad_task", r.text
        with connect(srv.ws_url) as ws:
            from retarget.synthetic_hand import head_pose, synthetic_hand
            from server.protocol import encode_frame

            recv_json(ws, "hello")
            ws.send(
                encode_frame(
                    seq=1, t_ms=0, head=head_pose(), right_hand=synthetic_hand((0.2, 1.2, -0.3))
                )
            )
            ws.send(json.dumps({"type": "record_start", "task": "x\x1b[2Jy"}))
            error = recv_json(ws, "error")
            assert error["code"] == "bad_task" and "U+001B" in error["message"]
        assert not srv.status()["recording"]["active"]
    finally:
        srv.stop()
    # A dataset written by something else may hold such a task: it is printed escaped.
    ds = make_dataset(tmp_path / "ds", tasks=("plain", "evil \x1b]0;title\x07 \x1b[2J\nnext"))
    code, out, _ = run_cli(capsys, "episodes", "list", str(ds))
    assert code == 0 and "\x1b" not in out and "\x07" not in out
    assert "evil \\x1b]0;title\\x07 \\x1b[2J\\nnext" in out
