"""Keyboard ramp/decay reproduces MetaDrive's feel; key maps load and reject conflicts."""

import pytest

from agsa.errors import ConfigError
from app.core.devices.base import ConnectionState
from app.core.devices.config import KeyboardConfig, from_mapping
from app.core.devices.keyboard import KeyboardDevice


class FakeClock:
    """A monotonic clock the test advances by hand (only time is faked, not the device)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def kb():
    dev = KeyboardDevice(clock=FakeClock())
    dev.start()
    yield dev
    dev.stop()


def steps(dev, n):
    return [dev.poll() for _ in range(n)]


def test_steering_ramps_by_0_04_and_decays_by_0_25(kb):
    kb.key_press("a")
    s = steps(kb, 5)
    assert [round(x.steering, 6) for x in s] == [0.04, 0.08, 0.12, 0.16, 0.2]
    s = steps(kb, 30)
    assert s[-1].steering == 1.0  # clipped at full lock
    kb.key_release("a")
    s = steps(kb, 5)
    assert [round(x.steering, 6) for x in s] == [0.75, 0.5, 0.25, 0.0, 0.0]


def test_steering_back_across_centre_is_faster(kb):
    kb.key_press("d")
    steps(kb, 5)
    assert kb.latest().steering == pytest.approx(-0.2)
    kb.key_press("left")  # pressed last: wins over the held "d"
    s = steps(kb, 2)
    assert s[0].steering == pytest.approx(0.05)  # -0.2 + 0.25 (reverse increment)
    assert s[1].steering == pytest.approx(0.09)  # then the normal 0.04
    kb.key_release("left")
    assert kb.poll().steering == pytest.approx(0.09 - 0.25)  # "d" still held: reverse toward right


def test_throttle_and_brake_ramp_and_decay(kb):
    kb.key_press("w")
    s = steps(kb, 3)
    assert [round(x.throttle, 6) for x in s] == [0.1, 0.2, 0.3]
    kb.key_release("w")
    s = steps(kb, 2)
    assert [round(x.throttle, 6) for x in s] == [0.1, 0.0]
    kb.key_press("s")
    s = steps(kb, 3)
    assert [x.throttle for x in s] == [-0.5, -1.0, -1.0]
    kb.key_release("s")
    s = steps(kb, 3)
    assert [x.throttle for x in s] == [-0.5, 0.0, 0.0]


def test_a_tap_between_polls_still_counts(kb):
    kb.key_press("w")
    kb.key_release("w")
    assert kb.poll().throttle == pytest.approx(0.1)
    assert kb.poll().throttle == pytest.approx(0.0)


def test_button_press_emits_once_with_event_time_and_shows_in_sample(kb):
    got = []
    kb.sig_button.connect(lambda name, t: got.append((name, t)))
    kb.key_press("Space", t_mono=123.5)
    kb.key_press("space", t_mono=123.6)  # auto-repeat: no second press
    sample = kb.poll()
    assert got == [("take_over", 123.5)]
    assert "take_over" in sample.buttons
    kb.key_release("space")
    assert kb.poll().buttons == frozenset()
    assert got == [("take_over", 123.5)]  # polling does not re-emit


def test_release_all_on_focus_loss(kb):
    kb.key_press("a")
    kb.key_press("w")
    steps(kb, 2)
    kb.release_all()
    s = steps(kb, 2)
    assert s[-1].steering == 0.0 and s[-1].throttle == 0.0


def test_unbound_key_is_not_handled(kb):
    assert not kb.key_press("f12")
    assert kb.handles("W")


def test_tunable_feel_and_rebinding_from_a_profile_table():
    cfg = from_mapping(
        KeyboardConfig,
        {"steering_increment": 0.1, "keys": {"steer_left": ["j"], "take_over": ["t"]}},
        "devices.keyboard",
    )
    assert cfg.keys["steer_right"] == ("d", "right")  # merged over the defaults
    dev = KeyboardDevice(cfg, clock=FakeClock())
    dev.start()
    dev.key_press("j")
    assert dev.poll().steering == pytest.approx(0.1)
    assert not dev.handles("space")
    dev.key_press("a")  # no longer bound
    assert dev.poll().steering == pytest.approx(0.2)


def test_conflicting_keys_and_unknown_fields_name_the_field():
    with pytest.raises(ConfigError, match=r"devices.keyboard.keys.take_over: key 'w'"):
        from_mapping(KeyboardConfig, {"keys": {"take_over": ["w"]}}, "devices.keyboard")
    with pytest.raises(ConfigError, match=r"devices.keyboard.steer_speed: unknown setting"):
        from_mapping(KeyboardConfig, {"steer_speed": 1}, "devices.keyboard")
    with pytest.raises(ConfigError, match=r"devices.keyboard.steering_decay must be a number"):
        from_mapping(KeyboardConfig, {"steering_decay": "fast"}, "devices.keyboard")
    with pytest.raises(ConfigError, match=r"keys.honk: unknown control"):
        from_mapping(KeyboardConfig, {"keys": {"honk": ["x"]}}, "devices.keyboard")


def test_stopped_keyboard_reads_neutral_and_signals_state():
    dev = KeyboardDevice(clock=FakeClock())
    events = []
    dev.sig_connected.connect(lambda d: events.append(("up", d)))
    dev.sig_disconnected.connect(lambda d, r: events.append(("down", d, r)))
    dev.start()
    dev.key_press("w")
    assert dev.poll().throttle > 0
    dev.stop()
    assert dev.state is ConnectionState.STOPPED
    assert dev.poll().throttle == 0.0
    assert events == [("up", "keyboard"), ("down", "keyboard", "stopped")]
