"""The session state machine: idle → engaged ⇄ paused, estopped until cleared."""

from __future__ import annotations

import pytest

from server.hearing import Hearing
from server.session import DEAF_LIMIT_NS, Session, SessionError, TeleopState

MS = 1_000_000


def live_session(now: int = 1_000 * MS) -> Session:
    s = Session()
    s.operator_changed(True)
    s.input_seen(now)
    return s


def test_engage_needs_a_connected_operator_with_fresh_input() -> None:
    s = Session()
    with pytest.raises(SessionError) as err:
        s.engage(0)
    assert err.value.code == "no_input"
    s.operator_changed(True)
    s.input_seen(1_000 * MS)
    with pytest.raises(SessionError):
        s.engage(1_000 * MS + 151 * MS)
    assert s.engage(1_000 * MS + 100 * MS) is TeleopState.ENGAGED


def test_every_engage_asks_for_a_new_anchor() -> None:
    s = live_session()
    e0 = s.anchor_epoch
    s.engage(1_000 * MS)
    s.pause()
    s.input_seen(2_000 * MS)
    s.engage(2_000 * MS)
    assert s.anchor_epoch == e0 + 2


def test_scale_change_re_anchors_and_is_bounded() -> None:
    s = live_session()
    e0 = s.anchor_epoch
    s.set_scale(0.3)
    assert s.anchor_epoch == e0 + 1 and s.scale == 0.3
    s.set_scale(0.3)
    assert s.anchor_epoch == e0 + 1
    with pytest.raises(SessionError) as err:
        s.set_scale(5.0)
    assert err.value.status == 422


def test_estop_is_left_only_by_an_explicit_clear() -> None:
    s = live_session()
    s.engage(1_000 * MS)
    s.estop()
    assert s.state is TeleopState.ESTOPPED
    with pytest.raises(SessionError) as err:
        s.engage(1_000 * MS)
    assert err.value.code == "estopped"
    assert s.pause() is TeleopState.ESTOPPED
    assert s.clear_estop() is TeleopState.IDLE


def test_watchdog_pauses_on_stale_input_and_on_lost_hand() -> None:
    s = live_session()
    s.engage(1_000 * MS)
    s.watchdog(1_100 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED
    s.watchdog(1_151 * MS, hand_tracked=True)
    assert s.state is TeleopState.PAUSED and "stale" in s.reason

    s = live_session()
    s.engage(1_000 * MS)
    s.watchdog(1_010 * MS, hand_tracked=False)
    assert s.state is TeleopState.PAUSED and "tracking lost" in s.reason


def test_a_silence_counts_only_while_the_server_could_hear() -> None:
    """The event loop stalled at 1 000 ms (its heartbeat stops): the frames wait in the socket
    buffer; the watchdog does not take that for a silent operator. Once the loop runs again
    with nothing read, the silence counts from the last frame, the stall included."""
    s, hearing = live_session(), Hearing()
    s.heard_ns = hearing.heard_ns
    hearing.beat(996 * MS)
    hearing.beat(1_000 * MS)  # heard up to 996 ms; then nothing: the loop is stalled
    s.engage(1_000 * MS)
    s.watchdog(1_300 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED  # 300 ms after the last frame, the server deaf
    s.input_seen(1_310 * MS)  # the loop runs: the backlog is read, the newest frame posted
    hearing.beat(1_310 * MS)
    hearing.beat(1_314 * MS)
    s.watchdog(1_320 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED
    hearing.beat(1_460 * MS)  # listening, and nothing came: 150 ms of real silence
    hearing.beat(1_465 * MS)
    s.watchdog(1_465 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED  # heard up to 1 460 ms: 150 ms, not more
    hearing.beat(1_469 * MS)
    s.watchdog(1_470 * MS, hand_tracked=True)
    assert s.state is TeleopState.PAUSED
    assert s.reason == "input stale: no tracked hand or controller for 155 ms (the limit is 150 ms)"


def test_a_server_deaf_past_the_limit_pauses_and_a_gap_in_the_senders_clock_pauses() -> None:
    s, hearing = live_session(), Hearing()
    s.heard_ns = hearing.heard_ns
    hearing.beat(999 * MS)
    hearing.beat(1_000 * MS)  # and never again: the server is frozen
    s.engage(1_000 * MS)
    s.watchdog(1_000 * MS + DEAF_LIMIT_NS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED
    s.watchdog(1_001 * MS + DEAF_LIMIT_NS, hand_tracked=True)
    assert s.state is TeleopState.PAUSED and "could not read" in s.reason

    # Read in one batch after a stall, the operator's own timestamps show a 200 ms silence:
    # that pauses as a silence the server heard would have (a gap at the window does not).
    s = live_session()
    s.engage(1_000 * MS)
    s.input_seen(1_010 * MS, sender_gap_ns=150 * MS)
    s.watchdog(1_011 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED
    s.input_seen(1_020 * MS, sender_gap_ns=200 * MS)
    s.watchdog(1_021 * MS, hand_tracked=True)
    assert s.state is TeleopState.PAUSED and "200 ms by their own timestamps" in s.reason
    s.input_seen(1_030 * MS)
    s.engage(1_030 * MS)  # a new engage forgets the old gap
    s.watchdog(1_031 * MS, hand_tracked=True)
    assert s.state is TeleopState.ENGAGED


def test_disconnect_pauses() -> None:
    s = live_session()
    s.engage(1_000 * MS)
    s.operator_changed(False)
    assert s.state is TeleopState.PAUSED
    assert s.snapshot()["operator_connected"] is False


def test_terminal_enter_estops_and_clear_clears() -> None:
    from server.terminal import handle_line

    s = live_session()
    s.engage(1_000 * MS)
    assert "E-STOP" in handle_line("\n", s)
    assert s.state is TeleopState.ESTOPPED
    assert "cleared" in handle_line("clear\n", s)
    assert s.state is TeleopState.IDLE


def test_a_command_in_flight_at_an_estop_lands_before_the_halt_and_none_after() -> None:
    import threading
    import time

    s = live_session()
    s.engage(1_000 * MS)
    log: list[str] = []
    s.on_estop.append(lambda: log.append("halt"))
    in_flight = threading.Event()

    def slow_send() -> None:  # the robot takes 50 ms to accept a command
        in_flight.set()
        time.sleep(0.05)
        log.append("command")

    sender = threading.Thread(target=s.send_if, args=((TeleopState.ENGAGED,), slow_send))
    sender.start()
    assert in_flight.wait(1.0)
    s.estop()  # arrives while the command is in flight
    sender.join(1.0)
    assert log == ["command", "halt"]  # the halt comes last, so it wins
    assert not s.send_if((TeleopState.ENGAGED,), lambda: log.append("late command"))
    assert log == ["command", "halt"]


def test_the_operators_paused_socket_holds_the_hearing_back_at_its_last_read() -> None:
    """After a stall the loop works through a batch one message a turn, its socket's reading
    paused meanwhile: the frames behind it are in the kernel, unheard, however often it beats."""
    hearing = Hearing()
    hearing.operator_reader = 7
    hearing.beat(1_000 * MS)
    hearing.hold(8, 1_001 * MS)  # a viewer's socket: no say in the operator's silence
    hearing.hold(7, 1_002 * MS)  # the operator's batch, read at 1 002 ms
    for t in range(1_004, 1_300, 4):
        hearing.beat(t * MS)
    assert hearing.heard_ns() == 1_002 * MS
    hearing.release(7)  # the batch is through: the socket reads again
    hearing.beat(1_304 * MS)
    hearing.beat(1_308 * MS)
    assert hearing.heard_ns() == 1_304 * MS
