"""The CAN path end to end on python-can's virtual bus, with a real sender thread."""

import struct
import threading
import time
import uuid

import can
import pytest

from agsa.errors import ConfigError
from app.core.devices.base import ConnectionState
from app.core.devices.can_wheel import CanWheel, decode_field, load_can_config
from app.core.devices.config import CanField, CanWheelConfig
from app.core.devices.events import DeviceEventRecorder, ListSink
from app.core.devices.monitor import DeviceMonitor


def wheel_frame(steer: float, throttle: int, brake: int) -> can.Message:
    data = struct.pack("<hBB", round(steer * 32767), throttle, brake)
    return can.Message(arbitration_id=0x100, data=data, is_extended_id=False)


def button_frame(bits: int) -> can.Message:
    return can.Message(arbitration_id=0x101, data=[bits], is_extended_id=False)


BAD = [
    can.Message(arbitration_id=0x100, data=[1, 2], is_extended_id=False),  # too short for the pedals
    can.Message(arbitration_id=0x101, data=[], is_extended_id=False),  # no button byte
    can.Message(arbitration_id=0x100, is_error_frame=True, is_extended_id=False),
]
UNEXPECTED = [
    can.Message(arbitration_id=0x123, data=[9] * 8, is_extended_id=False),
    can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=4, is_extended_id=False),
]


def wait_for(pred, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_decode_field_endianness_signedness_scale():
    f = CanField(
        "steering",
        0x10,
        byte_offset=1,
        byte_length=2,
        byte_order="big",
        signed=True,
        scale=0.5,
        value_offset=1.0,
    )
    assert decode_field(bytes([0, 0xFF, 0xFE, 0]), f) == pytest.approx(-2 * 0.5 + 1.0)
    le = CanField("throttle", 0x10, byte_offset=0, byte_length=2, byte_order="little")
    assert decode_field(bytes([0x01, 0x02]), le) == 0x0201
    b = CanField("yes", 0x10, byte_offset=0, byte_length=1, bit=3)
    assert decode_field(bytes([0b1000]), b) is True and decode_field(bytes([0b0111]), b) is False


def test_can_wheel_end_to_end_with_malformed_frames_and_a_gap():
    channel = f"test-{uuid.uuid4().hex[:8]}"
    wheel = CanWheel(CanWheelConfig(channel=channel, stale_timeout_s=0.15))
    sink = ListSink()
    rec = DeviceEventRecorder(sink)
    rec.attach(wheel)
    presses = []
    wheel.sig_button.connect(lambda name, t: presses.append((name, t)))
    wheel.start()
    mon = DeviceMonitor(wheel, countdown_s=0.0)
    rec.attach_monitor(mon)

    phase = {"n": 1}
    resume = threading.Event()
    sent_press = {}

    def sender():
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            for i in range(20):  # phase 1: 0.2 s of frames at 100 Hz, bad frames mixed in
                bus.send(wheel_frame(0.5, 128, 0))
                if i == 5:
                    sent_press["t"] = time.monotonic()
                bus.send(button_frame(0b1 if 5 <= i < 8 else 0))  # periodic; take_over held 3 frames
                if i % 4 == 0:
                    for m in BAD + UNEXPECTED:
                        bus.send(m)
                time.sleep(0.01)
            phase["n"] = 2
            resume.wait(3.0)  # phase 2: silence (the gap) until the reader reports the stale bus
            for _ in range(20):  # phase 3: the wheel is back, now full right and braking
                bus.send(wheel_frame(-1.0, 0, 255))
                bus.send(button_frame(0b1))  # held through: a baseline, not a new press
                time.sleep(0.01)
        finally:
            bus.shutdown()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    try:
        assert wait_for(lambda: wheel.poll().steering > 0.49 and wheel.connected)
        s = wheel.latest()
        assert s.steering == pytest.approx(16384 / 32767)
        assert s.throttle == pytest.approx(128 / 255)
        assert abs(time.monotonic() - s.t_mono) < 0.1  # stamped at reception
        assert wait_for(lambda: phase["n"] == 2)
        wheel.poll()
        assert presses and presses[0][0] == "take_over"
        assert 0 <= presses[0][1] - sent_press["t"] < 0.05

        # The gap: no frame for longer than stale_timeout_s -> disconnected, session paused.
        assert wait_for(lambda: (wheel.poll(), wheel.state)[1] is ConnectionState.DISCONNECTED)
        assert mon.paused and wheel.poll().action == (0.0, 0.0)
        c = wheel.counts()
        assert c.ok >= 40 and c.malformed == 5 * 3 and c.unexpected == 5 * 2

        resume.set()
        assert wait_for(lambda: mon.tick() is not None and not mon.paused)
        s = wheel.poll()
        assert s.steering == -1.0 and s.throttle == -1.0 and "take_over" in s.buttons
        th.join(2.0)
    finally:
        resume.set()
        wheel.stop()
    assert [name for name, _ in presses] == ["take_over"]  # the held button after the gap is no press
    kinds = sink.kinds()
    # The monitor starts before the first frame: the session waits for the wheel (restored at once).
    assert kinds == [
        "connected",
        "device_restored",
        "button",
        "disconnected",
        "device_lost",
        "connected",
        "device_restored",
        "resumed",
        "disconnected",
    ]
    lost = next(e for e in sink.events if e.kind == "disconnected")
    assert lost.payload["reason"] == "stale" and lost.payload["frames_malformed"] >= 3
    assert sink.events[-1].kind == "disconnected" and sink.events[-1].payload["reason"] == "stopped"


def test_mapping_from_toml_and_bad_interface(tmp_path):
    p = tmp_path / "wheel.toml"
    p.write_text(
        'interface = "virtual"\nchannel = "x"\nstale_timeout_s = 0.3\n'
        '[[fields]]\ntarget = "steering"\narbitration_id = 0x2A0\nbyte_length = 2\nsigned = true\n'
        'byte_order = "big"\nscale = 0.0001\n'
    )
    cfg = load_can_config(p)
    assert cfg.fields[0].arbitration_id == 0x2A0 and cfg.fields[0].byte_order == "big"
    p.write_text('[[fields]]\ntarget = "horn"\narbitration_id = 1\n')
    with pytest.raises(ConfigError, match=r"wheel.toml.fields\[0\].*target 'horn'"):
        load_can_config(p)
    with pytest.raises(ConfigError, match="devices.can.interface 'nosuch'"):
        CanWheel(CanWheelConfig(interface="nosuch")).start()


def test_missing_adapter_waits_and_retries_without_raising():
    # socketcan without the kernel module / interface: opening fails with OSError.
    wheel = CanWheel(CanWheelConfig(interface="socketcan", channel="nosuchcan0", reopen_interval_s=0.03))
    wheel.start()
    try:
        assert wheel.state is ConnectionState.DISCONNECTED
        assert wheel.poll().action == (0.0, 0.0)
        assert wait_for(lambda: wheel.counts().bus_errors >= 3, timeout=2.0)  # keeps retrying
        assert wheel.describe()["bus_errors"] >= 3
    finally:
        t0 = time.monotonic()
        wheel.stop()
    assert time.monotonic() - t0 < 1.0 and wheel.state is ConnectionState.STOPPED
