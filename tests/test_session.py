"""The session state machine: idle → engaged ⇄ paused, estopped until cleared."""

from __future__ import annotations

import pytest

from server.session import Session, SessionError, TeleopState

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
