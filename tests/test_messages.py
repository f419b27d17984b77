"""One definition of every JSON message (server/messages.py, docs/protocol.md).

The checked-in JSON Schema and TypeScript types must be what the models produce (regenerate with
`make messages`), and the shared vectors of tests/data/messages.json decode through the models as
webxr_client/tests/messages.test.ts decodes them on the page's side.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from server import messages
from server.messages import (
    CLIENT_TYPES,
    SERVER_MESSAGE,
    MessageError,
    decode_client,
    dump_json,
    json_schema,
)

REPO = Path(__file__).resolve().parents[1]
SCHEMA = REPO / "webxr_client" / "messages.schema.json"
GENERATED = REPO / "webxr_client" / "messages.gen.ts"
VECTORS = json.loads((REPO / "tests" / "data" / "messages.json").read_text())
FIX = "run `make messages` and commit webxr_client/messages.schema.json and messages.gen.ts"


def test_checked_in_schema_is_what_the_models_give() -> None:
    assert json.loads(SCHEMA.read_text()) == json_schema(), FIX


def test_checked_in_typescript_is_what_the_schema_gives(tmp_path: Path) -> None:
    node = shutil.which("node")
    assert node is not None, "node is needed to generate the TypeScript types (make install)"
    assert (REPO / "node_modules" / "json-schema-to-typescript").is_dir(), "run make install"
    schema = tmp_path / "schema.json"
    schema.write_text(json.dumps(json_schema()))
    out = subprocess.run(
        [node, "webxr_client/gen_messages.mjs", str(schema), "--stdout"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert out == GENERATED.read_text(), FIX


def test_every_message_type_has_a_vector() -> None:
    assert sorted({m["type"] for m in VECTORS["client"]}) == sorted(CLIENT_TYPES)
    mapping = json_schema()["$defs"]["ServerMessage"]["discriminator"]["mapping"]
    assert sorted({m["type"] for m in VECTORS["server"]}) == sorted(mapping)


@pytest.mark.parametrize("vector", VECTORS["client"], ids=lambda v: v["type"])
def test_client_vectors_decode_and_encode_unchanged(vector: dict[str, Any]) -> None:
    message = decode_client(dict(vector))
    assert message.type == vector["type"]
    assert json.loads(dump_json(message)) == vector


@pytest.mark.parametrize("vector", VECTORS["server"], ids=lambda v: v["type"])
def test_server_vectors_decode_and_encode_unchanged(vector: dict[str, Any]) -> None:
    message = SERVER_MESSAGE.validate_python(vector)
    assert message.type == vector["type"]
    assert json.loads(dump_json(message)) == vector  # optional fields absent stay absent


@pytest.mark.parametrize("vector", VECTORS["invalid_client"], ids=lambda v: json.dumps(v["json"]))
def test_invalid_client_vectors_get_their_error_code(vector: dict[str, Any]) -> None:
    with pytest.raises(MessageError) as err:
        decode_client(dict(vector["json"]))
    assert err.value.code == vector["error"]
    assert err.value.message and "\n" not in err.value.message


@pytest.mark.parametrize("vector", VECTORS["lenient_client"], ids=lambda v: v["json"]["type"])
def test_lenient_fields_are_cleaned_not_refused(vector: dict[str, Any]) -> None:
    message = decode_client(dict(vector["json"]))
    assert json.loads(dump_json(message)) == vector["decoded"]


# Every model a REST route answers with (its `response_model`) has a vector.
REST_REPLIES = {
    "EpisodeDetail",
    "EpisodeList",
    "RecordingDetail",
    "RecordingStatus",
    "RecordingStopped",
    "StateReply",
    "TelemetryReply",
}


def test_every_rest_reply_model_has_a_vector_and_is_what_its_route_declares() -> None:
    from fastapi.routing import APIRoute

    from server.api import router as api_router
    from server.recording.routes import router as recording_router

    assert {v["model"] for v in VECTORS["rest"]} == REST_REPLIES
    routes = [r for r in (*api_router.routes, *recording_router.routes) if isinstance(r, APIRoute)]
    untyped = [r.path for r in routes if r.response_model is None]
    assert untyped == [], f"these routes answer untyped dicts: {untyped}"
    assert {r.response_model.__name__ for r in routes} - {"Status"} == REST_REPLIES


@pytest.mark.parametrize("vector", VECTORS["rest"], ids=lambda v: v["model"])
def test_rest_vectors_decode_and_encode_unchanged(vector: dict[str, Any]) -> None:
    model = getattr(messages, vector["model"])
    reply = model.model_validate(vector["json"])
    assert json.loads(reply.model_dump_json(exclude_unset=True)) == vector["json"]
    with pytest.raises(ValueError, match="surprise"):
        model.model_validate({**vector["json"], "surprise": 1})


def test_a_status_with_an_unknown_or_missing_field_is_refused() -> None:
    status = next(m for m in VECTORS["server"] if m["type"] == "status")
    extra = json.loads(json.dumps(status))
    extra["robot"]["surprise"] = 1
    missing = json.loads(json.dumps(status))
    del missing["teleop"]["scale"]
    for bad in (extra, missing):
        with pytest.raises(ValueError, match=r"robot\.surprise|teleop\.scale"):
            SERVER_MESSAGE.validate_python(bad)
