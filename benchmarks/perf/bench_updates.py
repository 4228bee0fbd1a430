"""Each network's update against its matrix-product bound, measured in the same run (issue 23 item 1).

    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/perf/bench_updates.py [--reps 20] [--only td3-hopper ...]
    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/perf/bench_updates.py --loop hopper [--steps 600]
    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/perf/bench_updates.py --cores hopper [--steps 600]

For TD3 and SAC on MetaDrive's shapes (obs 259, act 2) and Hopper's (obs 11, act 3), the gate's Q_g, the
reward model r_psi and the RLPD critic ensemble (10 critics, target over 2, LayerNorm, 3 x 256), one thread:
  - ms per update (this thread's CPU time, see ``_clock``): the real update on fixed random minibatches
    (the fastest of ``--rounds`` blocks of
    ``--reps``, alternating with the bound's blocks, so both see the same load), and
    ``+sample``: the same with the minibatch drawn from a filled buffer as the trainer does;
  - the update's FLOPs, counted from its own layer shapes: every matrix product the update needs (the
    forward passes, the weight gradients of the networks it trains, the input gradients backpropagation
    must form; never the critic's weight gradients in the actor step, which the update does not use);
  - the bound: exactly those matrix products run bare (torch.mm into preallocated outputs, same shapes),
    and the ratio update / bound. Elementwise work, the optimiser and Python are what the ratio measures.
``--loop metadrive|hopper``: the end-to-end loop in one process: env steps/s of the physics alone (a fixed
action), then of ``agsa``, ``rlif`` and ``pvp`` (``--conditions``) at one update per env step as ``simulate``
runs them, against min(physics-only rate, 1 / the bound of one step's updates), the bound summed over the
networks that step trained (the learner's case above, Q_g and r_psi where the condition trains them).
``--cores metadrive|hopper``: both cores (issue 23 item 3): one cell (the ``agsa`` loop with training, as
above) alone in a process pinned to core 0, then two at once pinned to cores 0 and 1, one torch thread each
(what Ray's ``num_cpus = 1`` per cell gives); prints the two cells' summed env steps/s (wall time) over the
one's. Meaningful only on an otherwise idle machine.
Not a test: the figures go into BENCHMARKS.md ("Training at the hardware's pace"). The script only uses the
learners' public update API, so it also runs against an older checkout (PYTHONPATH=that checkout) for the
"before" column.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


def _clock() -> float:
    """This thread's CPU seconds, not wall time: on the shared 2-core machine the other processes take the
    core away for whole time slices, which wall time would charge to whatever was running; what remains
    (caches and memory bandwidth shared with them) still counts, alike for an update and its bound."""
    return time.thread_time()


Gemm = tuple[int, int, int]  # (m, k, n): an (m x k) @ (k x n) product, 2 m k n FLOPs

SHAPES = {"metadrive": (259, 2), "hopper": (11, 3)}


def forward(widths: list[int], b: int) -> list[Gemm]:
    """The products of one MLP forward pass on b rows (widths = in, hidden..., out)."""
    return [(b, i, o) for i, o in zip(widths[:-1], widths[1:], strict=True)]


def backward(widths: list[int], b: int, weight_grads: bool = True, input_cols: int = 0) -> list[Gemm]:
    """The products of one MLP backward pass: dW = h^T g per layer (when trained), dh = g W for every layer but
    the first, and for the first only the ``input_cols`` input columns a gradient must reach (0 = none)."""
    out: list[Gemm] = []
    for li, (i, o) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        if weight_grads:
            out.append((i, b, o))
        if li > 0:
            out.append((b, o, i))
        elif input_cols:
            out.append((b, o, input_cols))
    return out


@dataclass(frozen=True)
class Case:
    name: str
    kind: str  # "td3", "sac", "gate", "rpsi"
    env: str
    learner: dict


def learner_gemms(case: Case, cfg, obs_dim: int, act_dim: int) -> list[Gemm]:
    """Per update (TD3's delayed actor step counted as 1 / policy_delay of one)."""
    b, h = cfg.batch_size, list(cfg.hidden)
    n = getattr(cfg, "critic_ensemble_size", 2)
    m = getattr(cfg, "critic_target_subset", 2)
    critic = [obs_dim + act_dim, *h, 1]
    if case.kind == "td3":
        actor = [obs_dim, *h, act_dim]
        g = forward(actor, b) + m * forward(critic, b)  # target: pi'(s'), the drawn target critics
        g += n * (forward(critic, b) + backward(critic, b))  # critic step
        actor_step = forward(actor, b) + forward(critic, b) + backward(critic, b, False, act_dim) + backward(actor, b)
        return g + _fraction(actor_step, cfg.policy_delay)
    actor = [obs_dim, *h, 2 * act_dim]
    delay = getattr(cfg, "sac_policy_delay", 1)
    g = forward(actor, b) + m * forward(critic, b)
    g += n * (forward(critic, b) + backward(critic, b))
    actor_step = forward(actor, b) + n * (forward(critic, b) + backward(critic, b, False, act_dim)) + backward(actor, b)
    return g + _fraction(actor_step, delay)


def _fraction(gemms: list[Gemm], every: int) -> list[Gemm]:
    """Products run once every ``every`` updates: kept with a weight, expanded by timing (see bound)."""
    return [(mm, k, nn, every) for mm, k, nn in gemms]  # type: ignore[misc]


def gate_gemms(obs_dim: int, act_dim: int, gcfg, rcfg, seg_rows: float) -> list[Gemm]:
    b, q = gcfg.batch_size, [obs_dim, *gcfg.hidden, 2]
    r = [obs_dim + act_dim, *rcfg.hidden, 1]
    rows = round(seg_rows)
    # double DQN target: online and target Q_g on s'; r_psi summed over the valid segment steps; Q_g(s) + backward
    return 2 * forward(q, b) + forward(r, rows) + forward(q, b) + backward(q, b)


def rpsi_gemms(obs_dim: int, act_dim: int, rcfg, seg_len: int) -> list[Gemm]:
    rows, r = 2 * rcfg.batch_size * seg_len, [obs_dim + act_dim, *rcfg.hidden, 1]
    return forward(r, rows) + backward(r, rows)


def flops(gemms: list) -> float:
    return sum(2.0 * g[0] * g[1] * g[2] / (g[3] if len(g) == 4 else 1) for g in gemms)


def bound_pass(gemms: list) -> Callable[[], float]:
    """One pass of exactly these products, bare: torch.mm into preallocated outputs, returning its seconds; a
    weighted product (run once every k updates) counts 1/k of its time."""
    mats = [(torch.randn(g[0], g[1]), torch.randn(g[1], g[2]), torch.empty(g[0], g[2]),
             1.0 / (g[3] if len(g) == 4 else 1)) for g in gemms]

    def once() -> float:
        total = 0.0
        for a, bm, out, w in mats:
            t = _clock()
            torch.mm(a, bm, out=out)
            total += w * (_clock() - t)
        return total

    return once


def interleaved_ms(steps: dict[str, Callable[[], object]], bound: Callable[[], float], reps: int,
                   rounds: int) -> dict[str, float]:
    """Blocks of ``reps`` of each step and of the bound, alternating for ``rounds`` rounds; the fastest block of
    each (ms). On a shared machine the minimum is the estimate least disturbed by the other processes, and
    alternating exposes the update and its bound to the same load."""
    for fn in steps.values():
        for _ in range(5):
            fn()
    for _ in range(5):
        bound()
    best = {k: float("inf") for k in [*steps, "bound"]}
    for _ in range(rounds):
        for k, fn in steps.items():
            t = _clock()
            for _ in range(reps):
                fn()
            best[k] = min(best[k], (_clock() - t) / reps * 1e3)
        best["bound"] = min(best["bound"], sum(bound() for _ in range(reps)) / reps * 1e3)
    return best


def learner_case(case: Case) -> tuple[dict[str, Callable[[], object]], list]:
    from agsa.buffers import learner_buffer
    from agsa.config import LearnerConfig, with_overrides
    from agsa.learners import build_learner

    obs_dim, act_dim = SHAPES[case.env]
    cfg = with_overrides(LearnerConfig(), {"algo": case.kind, **case.learner})
    torch.manual_seed(0)
    learner = build_learner(obs_dim, act_dim, cfg, torch.Generator().manual_seed(0))
    rng = np.random.default_rng(0)
    b = cfg.batch_size
    fixed = [torch.randn(b, obs_dim), torch.rand(b, act_dim) * 2 - 1, -torch.rand(b).round(),
             torch.randn(b, obs_dim), (torch.rand(b) < 0.02).float()]
    buf = learner_buffer(obs_dim, act_dim, 20_000)
    for _ in range(5000):
        buf.append(obs=rng.normal(size=obs_dim), actions=rng.uniform(-1, 1, act_dim), rewards=-float(rng.random() < 0.1),
                   next_obs=rng.normal(size=obs_dim), dones=float(rng.random() < 0.02))
    t = torch.as_tensor

    def sampled() -> None:
        batch = buf.sample(rng, b)
        learner.update(t(batch.obs), t(batch.actions), t(batch.rewards), t(batch.next_obs), t(batch.dones))

    steps = {"update": lambda: learner.update(*fixed), "sampled": sampled}
    return steps, learner_gemms(case, cfg, obs_dim, act_dim)


def gate_case(case: Case) -> tuple[dict[str, Callable[[], object]], list]:
    from agsa.buffers import Buffers, pad_segment
    from agsa.config import AGSAConfig
    from agsa.gating import ValueGateLearner
    from agsa.reward_model import RewardModel

    obs_dim, act_dim = SHAPES[case.env]
    cfg = AGSAConfig()
    seg = cfg.algorithm.takeover_steps
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    buffers = Buffers(obs_dim, act_dim, seg, 10_000, 10_000, 2_000)
    steps = []
    for i in range(5000):  # half takeovers (a T-step segment), half one-step agent transitions
        k = seg if i % 2 else 1
        steps.append(k)
        so, sa, sm = pad_segment(rng.normal(size=(k, obs_dim)), rng.uniform(-1, 1, (k, act_dim)), seg)
        buffers.d_g.append(obs=rng.normal(size=obs_dim), gate_actions=int(k > 1), eval_feedback=float(rng.random() < 0.5),
                           seg_obs=so, seg_actions=sa, seg_mask=sm, next_obs=rng.normal(size=obs_dim), dones=0.0,
                           steps=float(k), failures=0.0)
    for _ in range(1000):
        so, sa, sm = pad_segment(rng.normal(size=(seg, obs_dim)), rng.uniform(-1, 1, (seg, act_dim)), seg)
        buffers.d_p.append(seg_obs=so, seg_actions=sa, seg_mask=sm, prev_obs=so[::-1].copy(), prev_actions=sa,
                           prev_mask=sm, prefs=float(rng.choice([0.0, 0.5, 1.0])))
    rm = RewardModel(obs_dim, act_dim, cfg.reward_model)
    if case.kind == "gate":
        gate = ValueGateLearner(obs_dim, cfg)
        return ({"sampled": lambda: gate.update(buffers, rm, rng)},
                gate_gemms(obs_dim, act_dim, cfg.gating, cfg.reward_model, cfg.gating.batch_size * np.mean(steps)))
    return {"sampled": lambda: rm.update(buffers.d_p, rng)}, rpsi_gemms(obs_dim, act_dim, cfg.reward_model, seg)


RLPD = {"hidden": [256, 256, 256], "critic_layer_norm": True, "critic_ensemble_size": 10, "critic_target_subset": 2,
        "critic_actor_mean": True, "sac_backup_entropy": False, "sac_target_entropy_scale": 0.5, "weight_decay": 0.0}
CASES = [
    Case("td3-metadrive", "td3", "metadrive", {}),
    Case("sac-metadrive", "sac", "metadrive", {}),
    Case("td3-hopper", "td3", "hopper", {}),
    Case("sac-hopper", "sac", "hopper", {}),
    Case("gate-metadrive", "gate", "metadrive", {}),
    Case("gate-hopper", "gate", "hopper", {}),
    Case("rpsi-metadrive", "rpsi", "metadrive", {}),
    Case("rpsi-hopper", "rpsi", "hopper", {}),
    Case("rlpd2-hopper", "sac", "hopper", RLPD | {"critic_ensemble_size": 2}),
    Case("rlpd10-hopper", "sac", "hopper", RLPD),
    # learner.critic_precision = bfloat16: its bound stays the float32 products' (the ratio then shows the gain).
    Case("rlpd10-bf16-hopper", "sac", "hopper", RLPD | {"critic_precision": "bfloat16"}),
]


LOOP_PARTICIPANT = {"metadrive": "expert-medium", "hopper": "hopper-medium"}


def _run_loop(loop, trainer, n: int, trained: set[str],
              clock: Callable[[], float] = time.process_time) -> tuple[float, float]:
    """n env steps with one update per step as ``simulate`` runs them: (env steps/s, training ms per step) by
    ``clock`` (the process's CPU seconds by default: the simulator's threads count, other processes do not);
    ``trained`` collects the networks that updated."""
    from agsa.loop import StepRecord

    start, t_train = loop.stats.env_steps, 0.0
    t = clock()
    while loop.stats.env_steps - start < n:
        k = sum(isinstance(e, StepRecord) for e in loop.advance())
        if k:
            t1 = clock()
            st = trainer.train(k)
            loop.load_weights(trainer.publish())
            t_train += clock() - t1
            trained.update(g for g, row in (("learner", st.learner), ("gate", st.gate), ("rpsi", st.reward_model)) if row)
    return (loop.stats.env_steps - start) / (clock() - t), t_train / n * 1e3


def loop_rates(env_kind: str, conditions: list[str], steps: int, warmup: int, reps: int) -> None:
    """End-to-end env steps/s against min(physics, 1 / update bound), one process (issue 23 item 1)."""
    from agsa.conditions import get_condition
    from agsa.config import AGSAConfig, EnvConfig
    from agsa.loop import InteractionLoop
    from agsa.participants import make_participant
    from agsa.resolve import resolve_config
    from agsa.sim import make_env
    from agsa.trainer import Trainer

    env_cfg = EnvConfig() if env_kind == "metadrive" else EnvConfig(kind="mujoco", gym_id="Hopper-v5")
    env = make_env(env_cfg, split="train", seed=0)
    zero = np.zeros(env.act_dim, dtype=np.float32)
    env.reset()
    t0 = time.process_time()
    for _ in range(steps):
        if env.step(zero).done:
            env.reset()
    physics = steps / (time.process_time() - t0)
    print(f"{env_kind}: physics only {physics:.1f} env steps/s (obs {env.obs_dim}, act {env.act_dim})")
    print(f"{'condition':10s} {'steps/s':>8s} {'train ms/step':>13s} {'bound ms/step':>13s} {'ceiling':>8s} {'share':>6s}"
          f" {'attention':>9s}")
    for name in conditions:
        cond = get_condition(name)
        base = AGSAConfig()
        if env_kind == "hopper":  # the Hopper protocol's learner (study_protocols/hopper.toml: learner = "sac")
            from agsa.config import with_overrides

            base = with_overrides(base, {"learner": {"algo": "sac"}})
        if name == "pvp":  # PVP is TD3's (agsa/baselines/pvp.py) on either simulator
            from agsa.config import with_overrides

            base = with_overrides(base, {"learner": {"algo": "td3"}})
        cfg = resolve_config(cond, ("bench", base)).cfg  # the one resolution (agsa/resolve.py)
        torch.manual_seed(0)
        trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, 0)
        loop = InteractionLoop(env, trainer.make_agents(0), trainer.buffers, cfg,
                               make_participant(LOOP_PARTICIPANT[env_kind], 0), cond)
        trained: set[str] = set()

        _run_loop(loop, trainer, warmup, trained)
        trained.clear()
        rate, train_ms = _run_loop(loop, trainer, steps, trained)
        obs_dim, act_dim = env.obs_dim, env.act_dim
        SHAPES[env_kind] = (obs_dim, act_dim)
        gemms: list = []
        if "learner" in trained:
            case = Case("loop", cfg.learner.algo, env_kind, {})
            gemms += learner_gemms(case, cfg.learner, obs_dim, act_dim)
        if "gate" in trained:
            gemms += gate_gemms(obs_dim, act_dim, cfg.gating, cfg.reward_model,
                                cfg.gating.batch_size * (1 + (cfg.algorithm.takeover_steps - 1) * 0.5))
        if "rpsi" in trained:
            gemms += rpsi_gemms(obs_dim, act_dim, cfg.reward_model, cfg.algorithm.takeover_steps)
        once = bound_pass(gemms)
        bound = min(sum(once() for _ in range(reps)) / reps for _ in range(5)) * 1e3 if gemms else 0.0
        ceiling = min(physics, 1e3 / bound) if bound else physics
        print(f"  bound: {len(gemms)} products, {flops(gemms) / 1e6:.0f} MFLOP per env step")
        attention = loop.stats.human_steps / max(1, loop.stats.env_steps)
        print(f"{name:10s} {rate:8.1f} {train_ms:13.2f} {bound:13.2f} {ceiling:8.1f} {rate / ceiling:6.2f} {attention:9.2f}"
              f"  (trained: {', '.join(sorted(trained)) or 'nothing'})")
    env.close()


def _cell(env_kind: str, condition: str, core: int, steps: int, warmup: int, out: Any) -> None:
    """One grid cell's loop with training, pinned to one core with one torch thread; puts env steps/s."""
    os.sched_setaffinity(0, {core})
    torch.set_num_threads(1)
    from agsa.conditions import get_condition
    from agsa.config import AGSAConfig, EnvConfig, with_overrides
    from agsa.loop import InteractionLoop
    from agsa.participants import make_participant
    from agsa.resolve import resolve_config
    from agsa.sim import make_env
    from agsa.trainer import Trainer

    env_cfg = EnvConfig() if env_kind == "metadrive" else EnvConfig(kind="mujoco", gym_id="Hopper-v5")
    env = make_env(env_cfg, split="train", seed=core)
    cond = get_condition(condition)
    base = AGSAConfig() if env_kind == "metadrive" else with_overrides(AGSAConfig(), {"learner": {"algo": "sac"}})
    cfg = resolve_config(cond, ("bench", base)).cfg  # the one resolution (agsa/resolve.py)
    torch.manual_seed(core)
    trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, core)
    loop = InteractionLoop(env, trainer.make_agents(core), trainer.buffers, cfg,
                           make_participant(LOOP_PARTICIPANT[env_kind], core), cond)
    _run_loop(loop, trainer, warmup, set(), time.perf_counter)
    out.put(_run_loop(loop, trainer, steps, set(), time.perf_counter)[0])  # wall time: what two cells share
    env.close()


def core_scaling(env_kind: str, condition: str, steps: int, warmup: int, rounds: int) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    cores = sorted(os.sched_getaffinity(0))[:2]
    if len(cores) < 2:
        raise SystemExit("--cores needs two CPUs")
    print(f"{env_kind} {condition}: {steps} timed env steps per cell after {warmup}; cores {cores}")
    if warmup < 1000:  # before its buffers reach learning_starts a cell trains nothing and runs at acting speed
        print("  warning: --warmup < 1000: a cell may not train yet in the timed steps; the ratio then means nothing")
    for r in range(rounds):
        rates = {}
        for n in (1, 2):
            q = ctx.Queue()
            procs = [ctx.Process(target=_cell, args=(env_kind, condition, c, steps, warmup, q)) for c in cores[:n]]
            for p in procs:
                p.start()
            got = [q.get() for _ in procs]
            for p in procs:
                p.join()
            rates[n] = got
        one, two = rates[1][0], sum(rates[2])
        print(f"round {r + 1}: one cell {one:.1f} env steps/s; two cells {' + '.join(f'{x:.1f}' for x in rates[2])}"
              f" = {two:.1f}; ratio {two / one:.2f} (load {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20, help="updates per timing block")
    ap.add_argument("--rounds", type=int, default=7, help="alternating blocks of update and bound; the fastest counts")
    ap.add_argument("--only", nargs="*", help="case names (default: all)")
    ap.add_argument("--loop", choices=sorted(LOOP_PARTICIPANT), help="the end-to-end loop on this simulator instead")
    ap.add_argument("--cores", choices=sorted(LOOP_PARTICIPANT), help="one cell alone against two on two cores")
    ap.add_argument("--conditions", nargs="*", default=["agsa", "rlif", "pvp"])
    ap.add_argument("--steps", type=int, default=600, help="--loop: timed env steps per condition")
    ap.add_argument("--warmup", type=int, default=1000, help="--loop: env steps before timing (fills the buffers)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    import agsa

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}, torch {torch.__version__},"
          f" agsa from {os.path.dirname(agsa.__file__)}")
    if args.loop:
        loop_rates(args.loop, args.conditions, args.steps, args.warmup, args.reps)
        return
    if args.cores:
        core_scaling(args.cores, args.conditions[0], args.steps, args.warmup, args.rounds)
        return
    sq = bound_pass([(256, 256, 256)])
    sgemm = min(sum(sq() for _ in range(200)) / 200 for _ in range(5)) * 1e3
    print(f"256x256x256 sgemm: {sgemm:.3f} ms = {2 * 256**3 / sgemm / 1e6:.1f} GFLOP/s (fastest of 5 blocks)")
    print(f"{'case':16s} {'update ms':>9s} {'+sample':>8s} {'MFLOP':>7s} {'bound ms':>8s} {'ratio':>6s} {'+sample':>7s}"
          f" {'GFLOP/s':>7s}")
    for case in CASES:
        if args.only and case.name not in args.only:
            continue
        try:
            steps, gemms = learner_case(case) if case.kind in ("td3", "sac") else gate_case(case)
        except Exception as e:  # an older checkout without the ensemble options  # noqa: BLE001
            print(f"{case.name:16s} n/a ({type(e).__name__}: {str(e)[:60]})")
            continue
        best = interleaved_ms(steps, bound_pass(gemms), args.reps, args.rounds)
        ms, ms_s, bnd, f = best.get("update", best["sampled"]), best["sampled"], best["bound"], flops(gemms)
        print(f"{case.name:16s} {ms:9.2f} {ms_s:8.2f} {f / 1e6:7.1f} {bnd:8.2f} {ms / bnd:6.2f} {ms_s / bnd:7.2f}"
              f" {f / ms / 1e6:7.1f}")
    print(f"load after: {os.getloadavg()[0]:.2f}")

if __name__ == "__main__":
    main()
