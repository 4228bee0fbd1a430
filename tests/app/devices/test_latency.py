"""The latency injector delays by the configured amount on the monotonic clock, reproducibly."""

import time

import numpy as np
import pytest

from agsa.errors import ConfigError
from app.core.devices.base import InputSample
from app.core.devices.config import LatencyConfig
from app.core.devices.latency import LatencyInjector, draw_delay_ms

CONTROL_STEP_S = 0.1  # MetaDrive's control step: the tolerance the issue sets


def run_loop(inj, period_s, change_at_step, n_steps):
    """Drive at a fixed period on the real monotonic clock; return (t_change, t_first_effect)."""
    t_change = t_effect = None
    next_t = time.monotonic()
    for k in range(n_steps):
        now = time.monotonic()
        steer = 1.0 if k >= change_at_step else 0.0
        if k == change_at_step:
            t_change = now
        applied = inj.apply(InputSample(now, steer, 0.0), now)
        if t_effect is None and applied.sample.steering == 1.0:
            t_effect = now
            assert applied.latency_ms == pytest.approx(inj.cfg.mean_ms)
            assert applied.input_age_ms >= applied.latency_ms
        next_t += period_s
        time.sleep(max(0.0, next_t - time.monotonic()))
    return t_change, t_effect


def test_constant_latency_measured_on_the_monotonic_clock():
    inj = LatencyInjector(LatencyConfig(distribution="constant", mean_ms=250.0), np.random.default_rng(0))
    t_change, t_effect = run_loop(inj, period_s=0.05, change_at_step=2, n_steps=12)
    assert t_effect is not None
    delay = t_effect - t_change
    assert 0.25 <= delay < 0.25 + CONTROL_STEP_S


def test_random_latency_each_input_takes_effect_after_its_own_draw():
    cfg = LatencyConfig(distribution="uniform", min_ms=50.0, max_ms=200.0)
    inj = LatencyInjector(cfg, np.random.default_rng(7))
    expected = draw_delay_ms(cfg, np.random.default_rng(7))  # the first input's delay, same seed
    t0 = time.monotonic()
    inj.push(InputSample(t0, 0.7, 0.2))
    seen = None
    while time.monotonic() - t0 < 0.5:
        a = inj.effective()
        if a.sample.steering == 0.7:
            seen = time.monotonic() - t0
            assert a.latency_ms == pytest.approx(expected)
            break
        assert a.sample.action == (0.0, 0.0)  # hands-off until the first input is due
        time.sleep(0.01)
    assert seen is not None and expected / 1000 <= seen < expected / 1000 + CONTROL_STEP_S


def test_same_seed_same_delays_and_distribution_shapes():
    for cfg in (
        LatencyConfig(distribution="uniform", min_ms=20, max_ms=120),
        LatencyConfig(distribution="normal", mean_ms=100, std_ms=30, min_ms=10),
        LatencyConfig(distribution="lognormal", mean_ms=80, std_ms=40),
    ):
        a = [draw_delay_ms(cfg, g) for g in [np.random.default_rng(3)] for _ in range(50)]
        b = [draw_delay_ms(cfg, g) for g in [np.random.default_rng(3)] for _ in range(50)]
        c = [draw_delay_ms(cfg, g) for g in [np.random.default_rng(4)] for _ in range(50)]
        assert a == b and a != c
    rng = np.random.default_rng(0)
    u = [
        draw_delay_ms(LatencyConfig(distribution="uniform", min_ms=20, max_ms=120), rng) for _ in range(2000)
    ]
    assert 20 <= min(u) and max(u) <= 120
    n = [
        draw_delay_ms(LatencyConfig(distribution="normal", mean_ms=100, std_ms=20), rng) for _ in range(4000)
    ]
    assert np.mean(n) == pytest.approx(100, abs=2) and np.std(n) == pytest.approx(20, abs=2)
    ln = [
        draw_delay_ms(LatencyConfig(distribution="lognormal", mean_ms=80, std_ms=40), rng)
        for _ in range(4000)
    ]
    assert np.mean(ln) == pytest.approx(80, abs=4) and min(ln) > 0
    capped = LatencyConfig(distribution="normal", mean_ms=100, std_ms=100, max_ms=150)
    assert max(draw_delay_ms(capped, rng) for _ in range(500)) <= 150
    assert draw_delay_ms(LatencyConfig(), rng) == 0.0


def test_jitter_never_replays_an_older_input():
    clock = {"t": 0.0}
    inj = LatencyInjector(
        LatencyConfig(distribution="uniform", min_ms=0, max_ms=1),
        np.random.default_rng(0),
        clock=lambda: clock["t"],
    )
    # Queue by hand with chosen delays: the first input is slow, the second fast.
    inj._pending.extend([(0.3, 300.0, InputSample(0.0, 0.1, 0.0)), (0.15, 50.0, InputSample(0.1, 0.2, 0.0))])
    clock["t"] = 0.16
    assert inj.effective().sample.steering == 0.2
    clock["t"] = 0.31
    a = inj.effective()
    assert a.sample.steering == 0.2 and a.latency_ms == 50.0  # the late, older input is dropped
    assert a.input_age_ms == pytest.approx(210.0)


def test_speedup_and_record():
    inj = LatencyInjector(LatencyConfig(speedup=2.0), np.random.default_rng(0))
    assert inj.step_period_s(0.1) == pytest.approx(0.05)
    rec = inj.apply(InputSample(time.monotonic(), 0.3, 0.1)).as_record()
    assert rec["speedup"] == 2.0 and rec["latency_ms"] == 0.0 and rec["input_age_ms"] >= 0.0
    assert inj.settings()["distribution"] == "none"
    inj.reset()
    assert inj.applied() is None
    with pytest.raises(ConfigError, match="environment.speedup"):
        LatencyConfig(speedup=0)
    with pytest.raises(ConfigError, match="latency.max_ms"):
        LatencyConfig(distribution="uniform", min_ms=50, max_ms=10)
