"""ParticipantInput wires device, monitor, latency and events together (joystick over recorded samples)."""

import numpy as np

from app.core.devices.config import DevicesConfig, JoystickConfig, LatencyConfig
from app.core.devices.events import ListSink
from app.core.devices.joystick import JoystickDevice, ReplayBackend
from app.core.devices.session_input import ParticipantInput

REST = (0.0, 0.0, -1.0, 0.0, 0.0, -1.0)


def test_joystick_session_input_delays_pauses_and_records(tmp_path):
    clock = {"t": 10.0}
    now = lambda: clock["t"]  # noqa: E731
    backend = ReplayBackend(now)
    iid = backend.plug("pad", "Xbox 360 Controller", axes=REST)
    cfg = DevicesConfig(
        kind="joystick",
        resume_countdown_s=2.0,
        joystick=JoystickConfig(calibration_dir=str(tmp_path)),
        latency=LatencyConfig(distribution="constant", mean_ms=250.0, speedup=1.5),
    )
    dev = JoystickDevice(cfg.joystick, backend, clock=now)
    sink = ListSink()
    inp = ParticipantInput(cfg, sink, np.random.default_rng(1), device=dev, clock=now, seed=1)
    inp.start()
    backend.set_state(iid, (-1.0, 0.0, -1.0, 0.0, 0.0, 1.0))  # full left, full throttle from t=10.0
    seen = []
    for _ in range(4):
        a = inp.step(speed_kmh=30.0)
        seen.append((a.sample.steering, a.latency_ms, a.speedup))
        clock["t"] += 0.125  # exact in binary: no rounding at the due time
    # Input at 10.0 takes effect at 10.25 (the third step), never before.
    assert seen[0][0] == 0.0 and seen[1][0] == 0.0 and seen[2] == (1.0, 250.0, 1.5)
    assert inp.injector.step_period_s(0.1) == 0.1 / 1.5

    backend.unplug(iid)
    inp.step()
    assert inp.paused
    backend.plug("pad", "Xbox 360 Controller", axes=REST)
    inp.tick()
    clock["t"] += 2.1
    inp.tick()
    assert not inp.paused
    inp.stop()
    kinds = sink.kinds()
    assert kinds[:3] == ["connected", "latency_setting", "force_feedback"]
    assert sink.events[1].payload["mean_ms"] == 250.0 and sink.events[1].payload["seed"] == 1
    assert sink.events[2].payload["available"] is False
    assert kinds[3:] == [
        "disconnected",
        "device_lost",
        "connected",
        "device_restored",
        "resumed",
        "disconnected",
    ]
