"""Remote-operation effects: seeded control latency and the simulation speed-up (paper §4.2).

The paper inserts "random control latency and environment speedup during
training to simulate remote operation". Here each input sample gets its own
delay, drawn from a seeded generator, and takes effect once the monotonic
clock has passed `sample.t_mono + delay`. At every control step the sample in
effect is the newest *input* (by t_mono) whose delay has elapsed; an older
input that becomes due later is dropped, so jitter never replays stale
commands out of order. Until the first input is due the effect is hands-off
(a neutral sample).

Only driving (steering, throttle and the buttons held in the sample) is
delayed. Button press edges (`sig_button`) drive the takeover prompts, which
are local to the participant's screen in a remote-operation setting, so they
are not delayed.

`applied()` returns what every step should record: the drawn latency of the
sample in effect, its actual age at the step, and the speed-up factor.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from app.core.devices.base import Clock, InputSample
from app.core.devices.config import LatencyConfig


@dataclass(frozen=True, slots=True)
class AppliedInput:
    """The input in effect at one control step, and what the participant experienced."""

    sample: InputSample
    """The (delayed) input applied at this step; neutral until the first input is due."""
    latency_ms: float
    """The delay drawn for that input (0 for the neutral placeholder)."""
    input_age_ms: float
    """Now minus the input's t_mono: the drawn latency plus the wait for the control step."""
    speedup: float
    """Simulation speed-up factor in force."""

    def as_record(self) -> dict[str, float]:
        """Columns for the step record."""
        return {"latency_ms": self.latency_ms, "input_age_ms": self.input_age_ms, "speedup": self.speedup}


def draw_delay_ms(cfg: LatencyConfig, rng: np.random.Generator) -> float:
    """One delay in milliseconds from the configured distribution, truncated to [min_ms, upper_ms]."""
    d = cfg.distribution
    if d == "none":
        return 0.0
    if d == "constant":
        value = cfg.mean_ms
    elif d == "uniform":
        return float(rng.uniform(cfg.min_ms, cfg.max_ms))
    elif d == "normal":
        value = float(rng.normal(cfg.mean_ms, cfg.std_ms))
    else:  # lognormal, parameterised by the mean and std of the delay itself
        sigma2 = math.log1p((cfg.std_ms / cfg.mean_ms) ** 2)
        mu = math.log(cfg.mean_ms) - sigma2 / 2.0
        value = float(rng.lognormal(mu, math.sqrt(sigma2)))
    return min(max(value, cfg.min_ms), cfg.upper_ms)


class LatencyInjector:
    """Delays input samples by seeded random latencies on the monotonic clock."""

    def __init__(self, cfg: LatencyConfig, rng: np.random.Generator, clock: Clock = time.monotonic) -> None:
        self.cfg = cfg
        self._rng = rng
        self._clock = clock
        self._pending: deque[tuple[float, float, InputSample]] = deque()  # (due, delay_ms, sample)
        self._current: tuple[float, InputSample] | None = None  # (delay_ms, sample) in effect
        self._applied: AppliedInput | None = None

    @property
    def speedup(self) -> float:
        return self.cfg.speedup

    def step_period_s(self, control_dt: float) -> float:
        """Wall-clock seconds between control steps: simulated step length / speed-up."""
        return control_dt / self.cfg.speedup

    def settings(self) -> dict[str, object]:
        """The configuration, for the 'latency_setting' device event."""
        c = self.cfg
        return {
            "distribution": c.distribution,
            "mean_ms": c.mean_ms,
            "std_ms": c.std_ms,
            "min_ms": c.min_ms,
            "max_ms": c.max_ms,
            "cap_ms": c.cap_ms,
            "speedup": c.speedup,
        }

    def reset(self) -> None:
        """Forget queued input (between takeovers: the next one starts hands-off)."""
        self._pending.clear()
        self._current = None
        self._applied = None

    def push(self, sample: InputSample) -> float:
        """Queue one input; returns the delay drawn for it in milliseconds."""
        delay_ms = draw_delay_ms(self.cfg, self._rng)
        self._pending.append((sample.t_mono + delay_ms / 1000.0, delay_ms, sample))
        return delay_ms

    def effective(self, now: float | None = None) -> AppliedInput:
        """The input in effect now: the newest (by t_mono) input whose delay has elapsed."""
        now = self._clock() if now is None else now
        keep: deque[tuple[float, float, InputSample]] = deque()
        for due, delay_ms, sample in self._pending:
            if due <= now:
                if self._current is None or sample.t_mono >= self._current[1].t_mono:
                    self._current = (delay_ms, sample)
            else:
                keep.append((due, delay_ms, sample))
        # Inputs older than the one in effect can never win any more: drop them.
        cur_t = self._current[1].t_mono if self._current else -math.inf
        self._pending = deque(p for p in keep if p[2].t_mono > cur_t)
        if self._current is None:
            applied = AppliedInput(InputSample.neutral(now), 0.0, 0.0, self.cfg.speedup)
        else:
            delay_ms, sample = self._current
            applied = AppliedInput(sample, delay_ms, (now - sample.t_mono) * 1000.0, self.cfg.speedup)
        self._applied = applied
        return applied

    def apply(self, sample: InputSample, now: float | None = None) -> AppliedInput:
        """One control step: queue the fresh input and return the one in effect."""
        self.push(sample)
        return self.effective(now)

    def applied(self) -> AppliedInput | None:
        """What the last effective()/apply() returned (for the step record)."""
        return self._applied
