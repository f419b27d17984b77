"""Frame decoding and validation (docs/protocol.md), against the shared test vectors."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from retarget.synthetic_hand import head_pose, synthetic_hand
from server.protocol import (
    FRAME_BYTES,
    LAYOUT,
    MAGIC,
    FrameError,
    decode_frame,
    encode_frame,
    seq_is_older,
)

VECTORS = json.loads((Path(__file__).parent / "data" / "hand_frames.json").read_text())["vectors"]


def good_frame(seq: int = 1) -> bytes:
    return encode_frame(
        seq=seq,
        t_ms=1000.0,
        head=head_pose(),
        right_hand=synthetic_hand((0.2, 1.2, -0.3)),
    )


def poke(data: bytes, offset: int, fmt: str, value: object) -> bytes:
    buf = bytearray(data)
    struct.pack_into(fmt, buf, offset, value)
    return bytes(buf)


@pytest.mark.parametrize("vector", VECTORS, ids=[v["name"] for v in VECTORS])
def test_encoder_reproduces_shared_vectors_byte_for_byte(vector: dict) -> None:
    sections = {k: vector[k] for k in LAYOUT}
    data = encode_frame(seq=vector["seq"], t_ms=vector["t_ms"], wire_order=True, **sections)
    assert data.hex() == vector["hex"]


@pytest.mark.parametrize("vector", VECTORS, ids=[v["name"] for v in VECTORS])
def test_decoder_reads_shared_vectors_and_converts_to_wxyz(vector: dict) -> None:
    frame = decode_frame(bytes.fromhex(vector["hex"]))
    assert frame.seq == vector["seq"]
    assert frame.t_ms == vector["t_ms"]
    assert frame.flags == vector["flags"]
    if vector["right_hand"] is not None:
        wire = np.array(vector["right_hand"])
        np.testing.assert_allclose(frame.right_hand[:, :3], wire[:, :3], atol=0)
        np.testing.assert_allclose(frame.right_hand[:, 3], wire[:, 6], atol=0)  # w first
        np.testing.assert_allclose(frame.right_hand[:, 4:7], wire[:, 3:6], atol=0)
    else:
        assert frame.hand("right") is None
        assert not frame.right_hand.any()
    if vector["right_controller"] is not None:
        wire = np.array(vector["right_controller"])
        np.testing.assert_allclose(frame.right_controller[3], wire[6])
        np.testing.assert_allclose(frame.right_controller[7:], wire[7:])


@pytest.mark.parametrize("size", [0, 4, FRAME_BYTES - 1, FRAME_BYTES + 1, 1 << 20])
def test_wrong_size_is_rejected(size: int) -> None:
    with pytest.raises(FrameError) as err:
        decode_frame(b"XRH1" + bytes(max(0, size - 4)) if size >= 4 else bytes(size))
    assert err.value.code == "bad_size"


def test_wrong_magic_is_rejected() -> None:
    with pytest.raises(FrameError, match="XRH1") as err:
        decode_frame(b"XRH2" + good_frame()[4:])
    assert err.value.code == "bad_magic"


def test_undefined_flag_bits_are_rejected() -> None:
    with pytest.raises(FrameError) as err:
        decode_frame(poke(good_frame(), 16, "<I", 0b100010))
    assert err.value.code == "bad_flags"


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_value_in_valid_section_is_rejected(bad: float) -> None:
    offset = LAYOUT["right_hand"][0] + 4 * (7 * 9 + 1)  # index tip y
    with pytest.raises(FrameError) as err:
        decode_frame(poke(good_frame(), offset, "<f", bad))
    assert err.value.code == "non_finite"


def test_invalid_section_is_ignored_even_if_it_holds_garbage() -> None:
    offset = LAYOUT["left_hand"][0]  # left hand's valid bit is 0 in good_frame()
    frame = decode_frame(poke(good_frame(), offset, "<f", float("nan")))
    assert frame.hand("left") is None
    assert not frame.left_hand.any()


def test_position_beyond_ten_metres_is_rejected() -> None:
    offset = LAYOUT["head"][0]
    decode_frame(poke(good_frame(), offset, "<f", 9.8))  # head y is 1.6 m: |p| = 9.93
    with pytest.raises(FrameError) as err:
        decode_frame(poke(good_frame(), offset, "<f", 10.01))
    assert err.value.code == "out_of_range"


@pytest.mark.parametrize(("w", "ok"), [(1.009, True), (1.011, False), (0.98, False)])
def test_quaternion_norm_tolerance_is_one_percent(w: float, ok: bool) -> None:
    # Wrist of the right hand is identity (0, 0, 0, 1 in xyzw); qw sits at float index 6.
    offset = LAYOUT["right_hand"][0] + 4 * 6
    data = poke(good_frame(), offset, "<f", w)
    if ok:
        decode_frame(data)
    else:
        with pytest.raises(FrameError) as err:
            decode_frame(data)
        assert err.value.code == "bad_quaternion"


def test_older_seq_is_rejected_with_wraparound() -> None:
    assert seq_is_older(4, 5)
    assert not seq_is_older(5, 5)
    assert not seq_is_older(0, 0xFFFFFFFF)  # wrapped: 0 comes after 2^32-1
    assert seq_is_older(0xFFFFFFFF, 0)
    decode_frame(good_frame(seq=0), newest_seq=0xFFFFFFFF)
    with pytest.raises(FrameError) as err:
        decode_frame(good_frame(seq=9), newest_seq=10)
    assert err.value.code == "stale_seq"


def test_encode_then_decode_round_trips_poses() -> None:
    hand = synthetic_hand((0.1, 1.1, -0.4), (0.9, 0.1, 0.3, -0.2), pinch=0.4)
    hand[:, 3:] /= np.linalg.norm(hand[:, 3:], axis=1, keepdims=True)
    frame = decode_frame(encode_frame(seq=3, t_ms=1.5, right_hand=hand))
    np.testing.assert_allclose(frame.right_hand, hand, atol=1e-6)
    assert frame.right_valid and not frame.left_valid and not frame.head_valid


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=FRAME_BYTES - 4, max_size=FRAME_BYTES - 4))
def test_random_bytes_after_magic_never_raise_anything_but_frame_error(body: bytes) -> None:
    try:
        frame = decode_frame(MAGIC + body)
    except FrameError as exc:
        assert exc.code
        return
    for side in ("left", "right"):
        joints = frame.hand(side)
        if joints is not None:
            assert np.isfinite(joints).all()
