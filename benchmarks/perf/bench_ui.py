"""UI timing, offscreen: frame interval, control-step jitter, key-to-action latency.

Runs the real driving screen and controller on MetaDrive twice in one process, first with
background training off, then on (the TrainingWorker on its QThread with an unlimited
update budget, i.e. training as fast as it can: the worst case for the interface), and
prints for each:

- frame interval p50/p95/p99 (ms): time between consecutive paints of the simulation view;
- control-step jitter p50/p95/p99 (ms): |tick interval - nominal interval|;
- key-press-to-applied-action latency p50/p95/max (ms) and how many control steps after the
  key event the action was applied (target: the next one, i.e. 1).

The participant holds the take-over key in a human-gated condition (PVP) and taps the
steer-left key at random times; the latency is from the Qt key event to the start of the
control step whose executed action first steers left.

    PYTHONPATH=. .venv/bin/python benchmarks/perf/bench_ui.py --steps 300 --hz 10
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np  # noqa: E402

MODES = ("off", "paced", "flat-out")


def pct(xs, qs=(50, 95, 99)) -> str:
    if len(xs) == 0:
        return "n/a"
    a = np.asarray(xs)
    return " / ".join(f"{np.percentile(a, q):.1f}" for q in qs)


PREFILL = 300
"""Random-action transitions put in D_l and D_h before a training run, so PVP's update (which waits for more
than a batch in each buffer) trains from the first control step and every counted update is a real one."""


def prefill(buffers, env, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    obs = env.reset()
    for _ in range(n):
        a = rng.uniform(-1.0, 1.0, env.act_dim).astype(np.float32)
        res = env.step(a)
        buffers.d_l.append(obs=obs, actions=a, rewards=0.0, next_obs=res.obs, dones=float(res.terminated))
        buffers.d_h.append(obs=obs, human_actions=a, agent_actions=a, next_obs=res.obs,
                           dones=float(res.terminated), starts=0.0)
        obs = env.reset() if res.terminated or res.truncated else res.obs


def run_once(app, env, mode: str, steps: int, hz: float, seed: int) -> dict:
    """mode: 'off' | 'paced' (the app's block runner: updates_per_step per env step, weights published every
    BlockSchedule.publish_every env steps) | 'flat-out'."""
    from PySide6.QtCore import Qt, QTimer
    from PySide6.QtTest import QTest

    from agsa.block import BlockRunner, BlockSchedule
    from agsa.conditions import get_condition
    from agsa.config import AGSAConfig, with_overrides
    from agsa.events import StepRecord
    from agsa.loop import InteractionLoop
    from agsa.trainer import Trainer
    from app.core.devices.keyboard import KeyboardDevice
    from app.ui.driving_controller import BlockSpec, DrivingController
    from app.ui.driving_screen import DrivingScreen
    from app.ui.participant import ScreenParticipant
    from app.ui.training_worker import TrainingThread, TrainingWorker

    cond = get_condition("pvp")
    # Small warm-up thresholds so every network trains within the run.
    cfg = (with_overrides(AGSAConfig(), {"learner": {"learning_starts": 32},
                                                     "gating": {"learning_starts": 32}}))
    trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, seed)
    participant = ScreenParticipant()
    if mode != "off":
        prefill(trainer.buffers, env, PREFILL, seed)
    loop = InteractionLoop(env, trainer.make_agents(seed), trainer.buffers, cfg, participant, cond)
    kb = KeyboardDevice()
    kb.start()
    screen = DrivingScreen(kb)
    screen.resize(1400, 900)
    screen.show()
    worker = thread = None
    real = [0]
    if mode != "off":
        worker = TrainingWorker(trainer)
        thread = TrainingThread(worker)
        worker.sig_weights.connect(loop.load_weights)
        # Count the updates that trained the learner (a call on too little data returns no stats).
        worker.sig_progress.connect(lambda st: real.__setitem__(0, real[0] + (st.updates if st.learner else 0)))
        if mode == "flat-out":
            worker.add_budget(1e9)  # train as fast as possible: the worst case for the interface
        thread.start()
    spec = BlockSpec("bench", steps, hz, human_gated=True)
    runner = None
    if worker is not None:  # the app's schedule (agsa/block.py: publishing included), updates on the worker
        runner = BlockRunner(loop, BlockSchedule(env_steps=steps, updates_per_step=cfg.schedule.updates_per_step), worker)
    c = DrivingController(loop, env, kb, participant, spec, training=worker, runner=runner)
    screen.attach(c)
    screen.setFocus()
    rng = np.random.default_rng(seed)
    lat: list[float] = []
    ticks_after: list[int] = []
    state = {"t_key": None, "release_at": None}

    def on_events(events: list) -> None:
        now_tick = c.tick_times[-1] if c.tick_times else 0.0
        for ev in events:
            if not isinstance(ev, StepRecord) or state["t_key"] is None:
                continue
            if ev.controller == "human" and float(ev.executed_action[0]) > 0.0:
                t_key = state["t_key"]
                lat.append((now_tick - t_key) * 1000.0)
                ticks_after.append(sum(1 for t in c.tick_times if t >= t_key))
                state["t_key"] = None
                QTimer.singleShot(int(rng.uniform(30, 80)), lambda: QTest.keyRelease(screen, Qt.Key_A))
                QTimer.singleShot(int(rng.uniform(400, 900)), press)

    def press() -> None:
        if c.finished:
            return
        state["t_key"] = time.perf_counter()
        QTest.keyPress(screen, Qt.Key_A)

    c.sig_events.connect(on_events)
    QTest.keyPress(screen, Qt.Key_Space)  # hold take-over for the whole run
    c.start()
    QTimer.singleShot(1500, press)
    t0 = time.perf_counter()
    while c.sim_steps < steps and time.perf_counter() - t0 < steps / hz * 3 + 30:
        app.processEvents()
        time.sleep(0.0005)
    c.finish()
    QTest.keyRelease(screen, Qt.Key_Space)
    app.processEvents()  # deliver the last progress signals
    updates = real[0]
    if thread is not None:
        thread.stop()
    c.stop()
    paints = np.diff(np.asarray(screen.view.paint_times)) * 1000.0
    ticks = np.diff(np.asarray(c.tick_times)) * 1000.0
    jitter = np.abs(ticks - 1000.0 / hz)
    screen.detach()
    screen.close()
    kb.stop()
    return {"frame": paints, "jitter": jitter, "lat": lat, "ticks_after": ticks_after,
            "render": list(c.render_ms), "updates": updates, "steps": c.sim_steps,
            "wall": time.perf_counter() - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--hz", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from PySide6.QtWidgets import QApplication

    from agsa.config import EnvConfig
    from agsa.sim.env import DrivingEnv
    from app.ui import theme

    app = QApplication.instance() or QApplication(sys.argv[:1])
    theme.apply(app)
    env = DrivingEnv(EnvConfig(), split="train", seed=args.seed)
    results = {}
    try:
        for mode in MODES:
            results[mode] = run_once(app, env, mode, args.steps, args.hz, args.seed)
    finally:
        env.close()
    print(f"UI benchmark: {args.steps} control steps at {args.hz:g} Hz, offscreen, 400x400 top-down frames, "
          f"{os.cpu_count()} cores")
    print(f"{'':30s}" + "".join(f"{'training ' + m:>26s}" for m in MODES))
    rows = [
        ("frame interval p50/95/99 ms", lambda r: pct(r["frame"])),
        ("step jitter p50/95/99 ms", lambda r: pct(r["jitter"])),
        ("key->action p50/95/max ms", lambda r: pct(r["lat"], (50, 95, 100))),
        ("key applied on step +k (max)", lambda r: f"{max(r['ticks_after'] or [0])} (n={len(r['lat'])})"),
        ("render ms p50/95", lambda r: pct(r["render"], (50, 95))),
        ("learner updates that trained", lambda r: str(r["updates"])),
        ("env steps / wall s", lambda r: f"{r['steps']} / {r['wall']:.1f}"),
    ]
    for name, f in rows:
        print(f"{name:30s}" + "".join(f"{f(results[m]):>26s}" for m in MODES))
    p95_off = np.percentile(results["off"]["frame"], 95)
    for m in MODES[1:]:
        ratio = np.percentile(results[m]["frame"], 95) / p95_off
        print(f"p95 frame interval ratio {m}/off: {ratio:.2f} (target <= 1.5)")
    # Issue 23 item 3: the app trains paced (one update per env step on its worker thread, one torch thread).
    p99_off = np.percentile(results["off"]["frame"], 99)
    for m in MODES[1:]:
        ratio = np.percentile(results[m]["frame"], 99) / p99_off
        target = " (issue 23 target <= 1.2: the app's schedule)" if m == "paced" else " (stress case, not the app's)"
        print(f"p99 frame interval ratio {m}/off: {ratio:.2f}{target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
