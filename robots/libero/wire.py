"""The LIBERO worker's message format (version 1): length-prefixed JSON plus raw arrays.

Imported by both sides: the server (our venv) and the worker (`.venv-libero`, run as a script),
so it needs nothing but the standard library and numpy. docs/libero.md describes the format:

    u32 big-endian  length of the rest of the message (≤ MAX_MESSAGE)
    u32 big-endian  length of the JSON header
    JSON header     UTF-8 object: {"v": 1, "type": ..., ..., "arrays": [[name, dtype, shape], ...]}
    array bytes     each listed array's raw little-endian bytes, in order

No pickle: a message is data, never code. Unknown dtypes, sizes that do not add up and a wrong
version are `WireError`s.
"""

from __future__ import annotations

import json
import socket
import struct
from typing import Any

import numpy as np

VERSION = 1
MAX_MESSAGE = 64 * 1024 * 1024
DTYPES = ("<f8", "<f4", "|u1", "<i8")
_U32 = struct.Struct(">I")


class WireError(ValueError):
    """A malformed message (the peer is not a LIBERO worker of this version, or is broken)."""


def encode(header: dict[str, Any], arrays: dict[str, np.ndarray] | None = None) -> bytes:
    arrays = arrays or {}
    specs = []
    blobs = []
    for name, value in arrays.items():
        a = np.ascontiguousarray(value)
        dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
        if dtype.str not in DTYPES:
            a = a.astype("<f8")
        specs.append([name, a.dtype.str, list(a.shape)])
        blobs.append(a.tobytes())
    head = json.dumps({"v": VERSION, **header, "arrays": specs}, separators=(",", ":")).encode()
    body = _U32.pack(len(head)) + head + b"".join(blobs)
    if len(body) > MAX_MESSAGE:
        raise WireError(f"message of {len(body)} bytes is over the {MAX_MESSAGE}-byte limit")
    return _U32.pack(len(body)) + body


def decode(body: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """One message without its outer length prefix."""
    if len(body) < 4:
        raise WireError("message shorter than its header length")
    (n,) = _U32.unpack_from(body, 0)
    if 4 + n > len(body):
        raise WireError("header length runs past the message")
    try:
        header = json.loads(body[4 : 4 + n])
    except ValueError as exc:
        raise WireError(f"header is not JSON: {exc}") from None
    if not isinstance(header, dict):
        raise WireError("header is not a JSON object")
    if header.get("v") != VERSION:
        raise WireError(f"wire version {header.get('v')!r}, expected {VERSION}")
    arrays: dict[str, np.ndarray] = {}
    offset = 4 + n
    for spec in header.pop("arrays", []):
        try:
            name, dtype, shape = str(spec[0]), str(spec[1]), tuple(int(s) for s in spec[2])
        except (TypeError, ValueError, IndexError):
            raise WireError(f"bad array spec {spec!r}") from None
        if dtype not in DTYPES or any(s < 0 for s in shape):
            raise WireError(f"array {name!r}: dtype {dtype!r} / shape {shape} not allowed")
        size = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        if offset + size > len(body):
            raise WireError(f"array {name!r} runs past the message")
        arrays[name] = (
            np.frombuffer(body, dtype=dtype, count=size // np.dtype(dtype).itemsize, offset=offset)
            .reshape(shape)
            .copy()
        )
        offset += size
    if offset != len(body):
        raise WireError(f"{len(body) - offset} trailing bytes after the arrays")
    return header, arrays


def _recv_exactly(sock: socket.socket, n: int) -> bytes | None:
    chunks = []
    while n:
        chunk = sock.recv(min(n, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def recv(sock: socket.socket) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """The next message, or None when the peer closed the connection."""
    prefix = _recv_exactly(sock, 4)
    if prefix is None:
        return None
    (n,) = _U32.unpack(prefix)
    if n > MAX_MESSAGE:
        raise WireError(f"message of {n} bytes is over the {MAX_MESSAGE}-byte limit")
    body = _recv_exactly(sock, n)
    if body is None:
        return None
    return decode(body)


def send(
    sock: socket.socket, header: dict[str, Any], arrays: dict[str, np.ndarray] | None = None
) -> None:
    sock.sendall(encode(header, arrays))
