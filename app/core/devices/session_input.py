"""Everything a session needs from the devices, wired together in one object.

    inp = ParticipantInput(devices_cfg, sink, rng)   # sink: StoreDeviceSink(store, session_id)
    inp.start()
    ... each control step:  applied = inp.step(speed_kmh)  -> drive with applied.sample.action,
                            record applied.as_record() with the step
    ... from a UI timer:    inp.tick()                      -> hot-plug pause / countdown / resume
    inp.stop()

The device, the hot-plug monitor, the latency injector, force feedback and the
event recorder stay accessible as attributes for the UI (key events go to
`inp.device`, the countdown is `inp.monitor.remaining_s()`, pause/resume are
`inp.monitor.sig_device_lost` / `sig_resume`).
"""

from __future__ import annotations

import time

import numpy as np

from app.core.devices.base import Clock, InputDevice
from app.core.devices.config import DevicesConfig
from app.core.devices.events import DeviceEventRecorder, DeviceEventSink
from app.core.devices.factory import make_device
from app.core.devices.force_feedback import ForceFeedback
from app.core.devices.latency import AppliedInput, LatencyInjector
from app.core.devices.monitor import DeviceMonitor


class ParticipantInput:
    """Device + monitor + latency + force feedback + event recording for one session."""

    def __init__(
        self,
        cfg: DevicesConfig,
        sink: DeviceEventSink,
        rng: np.random.Generator,
        device: InputDevice | None = None,
        clock: Clock = time.monotonic,
        seed: int | None = None,
    ) -> None:
        self.cfg = cfg
        self.device = device or make_device(cfg, clock=clock)
        self.recorder = DeviceEventRecorder(sink, clock=clock)
        self.injector = LatencyInjector(cfg.latency, rng, clock=clock)
        self.force_feedback = ForceFeedback(cfg.force_feedback, self.device.info.name)
        self.monitor: DeviceMonitor | None = None
        self._clock = clock
        self._seed = seed

    def start(self) -> None:
        """Open the device and record its state, the latency setting and force-feedback support."""
        self.recorder.attach(self.device)
        self.device.start()
        self.monitor = DeviceMonitor(self.device, self.cfg.resume_countdown_s, clock=self._clock)
        self.recorder.attach_monitor(self.monitor)
        self.recorder.record(
            "latency_setting", self.device.info, {**self.injector.settings(), "seed": self._seed}
        )
        if self.device.kind != "keyboard":
            self.force_feedback.device_name = self.cfg.force_feedback.device_name or self.device.info.name
            self.force_feedback.open()
            self.recorder.record("force_feedback", self.device.info, self.force_feedback.status())

    @property
    def paused(self) -> bool:
        """True while the device is lost or the resume countdown runs."""
        return self.monitor is not None and self.monitor.paused

    def step(self, speed_kmh: float | None = None) -> AppliedInput:
        """One control step: poll, delay, update the centring force; returns what to apply and record."""
        applied = self.injector.apply(self.device.poll())
        if speed_kmh is not None:
            self.force_feedback.set_speed(speed_kmh)
        return applied

    def tick(self) -> None:
        """Hot-plug bookkeeping; call from a timer every few tens of milliseconds."""
        if self.monitor is not None:
            self.monitor.tick()

    def stop(self) -> None:
        self.force_feedback.close()
        if self.monitor is not None:
            self.monitor.disconnect()
        self.device.stop()
