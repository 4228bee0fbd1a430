"""The headless simulated study: loop + trainer inline, evaluation on held-out maps, metrics.

    run_simulation(SimulationSpec(...)) -> metrics dict (also DIR/metrics.json)

It trains on the protocol's training maps with a simulated participant, evaluates the
learning agent alone (no gate, no participant; paper §4) on the test maps every
``RunConfig.eval_every`` env steps (at the next episode end, because MetaDrive is
rebuilt to switch maps) and at the end, scores the participant driving alone on the
same test maps, and writes DIR/metrics.json, DIR/learning_curve.csv, DIR/test_episodes.csv (every
test episode of every evaluation: its env step, map seed, success, return, cost, route completion, length) and
DIR/checkpoint.pt, DIR/train_log.csv (attention rate, the dynamics instruments of
agsa/diagnostics.py and the losses every TRAIN_LOG_EVERY steps), DIR/takeovers.csv and
DIR/diagnostics.png. The block's schedule (updates per step, weight publishing, logging,
checkpoints, evaluations) is agsa/block.py's ``BlockRunner``, the one the headless session
and the app drive too; here the updates run inline, in the app on a worker thread.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agsa import table4
from agsa.block import TRAIN_LOG_EVERY, BlockHooks, BlockRunner, BlockSchedule
from agsa.checkpoint import load_checkpoint, save_checkpoint
from agsa.conditions import get_condition
from agsa.config import AGSAConfig, ConfigError, EnvConfig, RunConfig
from agsa.diagnostics import WINDOW_FIELDS, RunDiagnostics, plot_diagnostics
from agsa.errors import UserError
from agsa.evaluation import EvalSummary, evaluate_participant, evaluate_policy
from agsa.events import Event, StepRecord
from agsa.loop import InteractionLoop
from agsa.participants import make_participant
from agsa.resolve import ResolvedConfig, as_resolved
from agsa.trainer import Trainer

log = logging.getLogger("agsa.runner")

PROGRESS_FILE_SECONDS = 1.0
"""How often ``SimulationSpec.progress_file`` is rewritten (a grid display polls about as often)."""

TRAIN_LOG_FIELDS = [
    "env_step",
    "wall_seconds",
    "attention_rate",
    "takeovers",
    "train_safety_cost",
    "episodes",
    *WINDOW_FIELDS,
    "actor_loss",
    "qf_loss",
    "qf1",
    "gate_loss",
    "gate_q",
    "rm_loss",
    "rm_accuracy",
    "other_stats",
]

CURVE_FIELDS = [
    "env_step",
    "wall_seconds",
    "human_steps",
    "human_attention_rate",
    "takeovers",
    "train_safety_cost",
    "train_episodes",
    "test_episodes",
    "test_episodic_return",
    "test_episodic_cost",
    "test_success_rate",
    "test_route_completion",
    "test_normalized_return",
]
TEST_EPISODE_FIELDS = ["env_step", "map_seed", "success", "episodic_return", "episodic_cost", "route_completion",
                       "length", "normalized_return"]
"""test_episodes.csv: one row per test episode of every evaluation (the final one at the run's last env step);
an evaluation's maps are the first N test maps in seed order (agsa/evaluation.py evaluate_policy)."""


@dataclass
class SimulationSpec:
    """One headless run: a condition x participant x seed."""

    condition: str
    participant: str
    env_steps: int
    seed: int
    out_dir: Path
    cfg: AGSAConfig | ResolvedConfig = field(default_factory=AGSAConfig)
    """The run's configuration: a ResolvedConfig (``agsa.resolve.resolve_config``, as the CLI builds it), used
    as it is, or a plain AGSAConfig whose non-default fields are resolved above the condition's switches."""
    env_cfg: EnvConfig = field(default_factory=EnvConfig)
    run: RunConfig = field(default_factory=RunConfig)
    progress: bool = True
    """Show a tqdm progress bar on stderr."""
    resume: Path | None = None
    """Continue from this checkpoint (same condition) instead of starting afresh."""
    torch_threads: int = 1
    """Threads torch may use in this process; a benchmark cell gets as many as the CPUs reserved for it."""
    progress_file: Path | None = None
    """JSON file rewritten about once a second with the env steps done (``{"env_step", "env_steps"}``),
    for a benchmark driver that watches cells running in other processes or on other nodes."""
    protocol_condition: str | None = None
    """The protocol's name for the condition (``agsa-action-gate``) when it differs from the method that runs
    it (``agsa-selective``, ``condition``); metrics.json keeps both."""
    participant_alone_cache: Path | None = None
    """JSON file holding the participant-alone test scores. They depend only on the participant,
    the seed, the episode count and the env config, so a benchmark grid scores them once per
    (participant, seed) instead of once per cell; a file made under other settings is ignored."""


@dataclass
class _Clock:
    """Seconds spent training and evaluating, summed over the run's processes: a checkpoint carries the sums of
    the work it kept, so a resumed run's throughput counts every env step it reports (before, only the last
    process's seconds were counted, against all the run's steps)."""

    train: float = 0.0
    evaluation: float = 0.0


def human_involvement(stats: Any, human_gated: bool) -> int:
    """Table 4's 'human involvement steps' of the loop's stats so far (agsa/table4.py defines them)."""
    return table4.human_involvement(stats.env_steps, stats.human_steps, human_gated)


def run_simulation(
    spec: SimulationSpec,
    on_event: Callable[[Event], None] | None = None,
    *,
    env: Any = None,
    participant_factory: Callable[[int], Any] | None = None,
) -> dict[str, Any]:
    """Run the study; returns the metrics that were written to ``spec.out_dir/metrics.json``.

    ``env`` (a DrivingEnv-like object with ``use_split``, ``cfg.test_maps`` and ``close``) and
    ``participant_factory(seed)`` replace MetaDrive and ``spec.participant``'s profile; the
    fast tests use them to run this schedule on the toy chain world.
    """
    import torch

    torch.set_num_threads(spec.torch_threads)
    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    condition = get_condition(spec.condition)
    resolved = as_resolved(spec.cfg, condition)  # the one resolution of this run's configuration
    cfg = resolved.cfg
    t_start = time.perf_counter()

    if env is None:
        from agsa.sim import make_env

        env = make_env(spec.env_cfg, split="train", seed=spec.seed)

    def new_participant(seed: int) -> Any:
        if participant_factory is not None:
            return participant_factory(seed)
        return make_participant(spec.participant, seed=seed)

    participant = new_participant(spec.seed)
    _check_participant_env(participant, env)
    trainer = Trainer(env.obs_dim, env.act_dim, resolved, condition, spec.seed)
    agents = trainer.make_agents(spec.seed)
    loop = InteractionLoop(env, agents, trainer.buffers, resolved, participant, condition)
    curve: list[dict[str, Any]] = []
    test_episodes: list[dict[str, Any]] = []  # test_episodes.csv's rows: each evaluation's episodes
    extra: dict[str, Any] = {}
    if spec.resume is not None:
        extra = load_checkpoint(spec.resume, trainer, loop)
        curve = list(extra.get("curve", []))
        test_episodes = list(extra.get("test_episodes", []))  # checkpoints before it have none
        if "metrics" in extra and loop.stats.env_steps == 0:
            # A run's last checkpoint is written where its budget ran out, mid-episode as a rule; the loop
            # resumes only between episodes, so its state is not in it. Continuing would restart the step
            # count (and every schedule on it, e.g. the gate's epsilon) with trained networks.
            raise UserError(
                f"{spec.resume}: this is the final checkpoint of a finished run, written mid-episode without "
                "the interaction loop's state; it cannot be continued or extended (start a new run, or resume "
                "from a checkpoint written during the run)"
            )
    # The prior data is collected once, by the run's first process (a resumed D_l already holds it); its record
    # travels in the checkpoints so a resumed run's metrics.json still says what its buffer started with.
    prior: dict[str, Any] = dict(extra.get("prior_data") or {})
    if cfg.options.prior_expert_episodes and spec.resume is None:
        prior = fill_prior_data(env, participant, trainer.buffers.d_l, cfg.options.prior_expert_episodes)
    if on_event is not None:
        loop.sig_event.connect(on_event)

    carried = extra.get("clock")
    clock = _Clock(**carried) if carried else _Clock()
    timed_from = 0 if carried or spec.resume is None else loop.stats.env_steps  # a checkpoint without the sums

    def evaluate(episodes: int) -> EvalSummary:
        t0 = time.perf_counter()
        summary = evaluate_policy(env, lambda o: agents.policy.act(o, explore=False), episodes)
        env.use_split("train")
        clock.evaluation += time.perf_counter() - t0
        return summary

    def normalized(episode_return: float) -> float | str:
        """D4RL-normalised return where the env defines it (MuJoCo, Table 1's unit), else empty."""
        score = getattr(env, "normalized_score", None)
        return score(episode_return) if score is not None else ""

    def curve_row(summary: EvalSummary) -> dict[str, Any]:
        """Append the evaluation at the current env step; one row per env step.

        A run resumed from a checkpoint at (or past) its budget - a finished benchmark cell
        rerun - already has a row at this step; the new evaluation supersedes it.
        """
        s = loop.stats
        if curve and curve[-1]["env_step"] == s.env_steps:
            curve.pop()
            test_episodes[:] = [e for e in test_episodes if e["env_step"] != s.env_steps]
        test_episodes.extend({"env_step": s.env_steps, **e, "normalized_return": normalized(e["episodic_return"])}
                             for e in summary.episode_rows())
        row = {
            "env_step": s.env_steps,
            "wall_seconds": round(time.perf_counter() - t_start, 2),
            "human_steps": s.human_steps,
            "human_attention_rate": human_involvement(s, condition.participant_monitors) / max(1, s.env_steps),
            "takeovers": s.takeovers,
            "train_safety_cost": s.total_cost,
            "train_episodes": s.episodes_done,
            "test_episodes": summary.episodes,
            "test_episodic_return": summary.episodic_return,
            "test_episodic_cost": summary.episodic_cost,
            "test_success_rate": summary.success_rate,
            "test_route_completion": summary.route_completion,
            "test_normalized_return": normalized(summary.episodic_return),
        }
        curve.append(row)
        return row

    run = spec.run
    # Written row by row (flushed) so a long run can be watched while it trains.
    log_path = out / "train_log.csv"
    fields = TRAIN_LOG_FIELDS
    if spec.resume and log_path.exists() and log_path.stat().st_size:
        # A run resumed by a newer version keeps its file's columns (a figure added since is left out).
        with log_path.open(newline="") as fh:
            fields = next(csv.reader(fh))
    log_fh = log_path.open("a" if spec.resume else "w", newline="")
    log_writer = csv.DictWriter(log_fh, fieldnames=fields, restval="", extrasaction="ignore")
    if log_fh.tell() == 0:
        log_writer.writeheader()
    if spec.resume is None and (out / "takeovers.csv").exists():
        (out / "takeovers.csv").unlink()  # a fresh run's takeovers only
    hooks = _RunHooks(out, loop, condition.participant_monitors, log_writer, log_fh,
                      _progress(spec, loop.stats.env_steps), t_start)
    hooks.progress_file, hooks.env_steps_total = spec.progress_file, spec.env_steps

    def training_so_far() -> None:
        """The seconds trained since the last call into clock.train (before an evaluation, a checkpoint, the end)."""
        now = time.perf_counter()
        clock.train += now - hooks.t_train
        hooks.t_train = now

    def evaluate_due() -> None:
        training_so_far()
        row = curve_row(evaluate(run.eval_episodes))
        hooks.last_eval = f"succ {row['test_success_rate']:.2f} ret {row['test_episodic_return']:.0f}"
        hooks.t_train = time.perf_counter()

    def run_record(**more: Any) -> dict[str, Any]:
        """What a checkpoint carries besides the networks and buffers: what a resumed run must still report."""
        return {"curve": curve, "test_episodes": test_episodes, "prior_data": prior, "clock": asdict(clock), **more}

    def checkpoint_due() -> None:
        training_so_far()
        save_checkpoint(out / "checkpoint.pt", trainer, loop, run_record())

    hooks.on_evaluate = evaluate_due
    hooks.on_checkpoint = checkpoint_due
    schedule = BlockSchedule(
        env_steps=spec.env_steps,
        updates_per_step=cfg.schedule.updates_per_step,
        publish_every=run.publish_every,
        log_every=TRAIN_LOG_EVERY,
        checkpoint_every=run.checkpoint_every,
        eval_every=run.eval_every,
        answer_at_budget=False,
    )
    hooks.t_train = time.perf_counter()
    BlockRunner.inline(loop, trainer, schedule, hooks).run()
    training_so_far()
    if hooks.bar is not None:
        hooks.bar.close()
    diag = hooks.diag

    final = evaluate(run.final_eval_episodes)
    curve_row(final)
    t0 = time.perf_counter()
    alone = _participant_alone(spec, run, lambda: evaluate_participant(env, new_participant(spec.seed), run.participant_episodes))
    clock.evaluation += time.perf_counter() - t0
    env.close()

    s = loop.stats
    involvement = human_involvement(s, condition.participant_monitors)
    metrics: dict[str, Any] = {
        "condition": condition.name,
        "protocol_condition": spec.protocol_condition or condition.name,
        "participant": spec.participant,
        "seed": spec.seed,
        "env_steps": s.env_steps,
        "wall_seconds": round(time.perf_counter() - t_start, 2),
        "train": {
            "human_involvement_steps": involvement,
            "human_attention_rate": involvement / max(1, s.env_steps),
            "human_control_steps": s.human_steps,
            "agent_steps": s.agent_steps,
            "takeovers": s.takeovers,
            "total_safety_cost": s.total_cost,
            "episodes": s.episodes_done,
            "success_rate": s.successes / max(1, s.episodes_done),
            "updates": trainer.updates,
            "judged_needed_rate": s.evaluations_yes / s.evaluations if s.evaluations else None,
            "truly_needed_rate": s.truths_yes / s.truths if s.truths else None,
            "learner_penalised_share": s.learner_penalised / s.learner_transitions if s.learner_transitions else None,
            "agent_failures": s.agent_failures,
            "stagnations": s.stagnations,  # option stagnation_as_failure (counted in agent_failures too)
            "buffer_sizes": {k: len(b) for k, b in trainer.buffers.named().items()},
        },
        "test": _with_normalized(final.as_dict(), env),
        "participant_alone": _with_normalized(alone, env),
        "throughput": {
            "train_wall_seconds": round(clock.train, 2),
            "eval_wall_seconds": round(clock.evaluation, 2),
            "env_steps_per_second": (s.env_steps - timed_from) / max(1e-9, clock.train),
            "timed_from_env_step": timed_from,
            "updates_per_env_step": cfg.schedule.updates_per_step,
        },
        "prior_data": prior or None,
        "config": _jsonable(asdict(cfg)),
        "config_set_by": resolved.to_json()["set_by"],
        "env_config": _jsonable(asdict(spec.env_cfg)),
        "run_config": _jsonable(asdict(run)),
    }
    boundary_loop = loop if loop.at_episode_boundary else None  # the loop resumes only between episodes
    save_checkpoint(out / "checkpoint.pt", trainer, boundary_loop, run_record(metrics=metrics))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    with (out / "learning_curve.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
        w.writeheader()
        w.writerows(curve)
    with (out / "test_episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TEST_EPISODE_FIELDS)
        w.writeheader()
        w.writerows(test_episodes)
    log_fh.close()
    diag.write_takeovers(out / "takeovers.csv", append=True)
    try:
        plot_diagnostics(out / "train_log.csv", out / "diagnostics.png", f"{condition.name} / {spec.participant} / seed {spec.seed}")
    except (ValueError, OSError) as exc:  # a figure must never cost a run its metrics
        log.warning("diagnostics figure not written: %s", exc)
    log.info("wrote %s", out / "metrics.json")
    return metrics


class _RunHooks(BlockHooks):
    """simulate's side of the schedule: the dynamics instruments, train_log.csv rows, the progress bar."""

    def __init__(self, out: Path, loop: InteractionLoop, human_gated: bool, writer: csv.DictWriter, fh: Any,
                 bar: Any, t_start: float) -> None:
        self.out, self.loop, self.human_gated = out, loop, human_gated
        self.writer, self.fh, self.bar, self.t_start = writer, fh, bar, t_start
        self.diag = RunDiagnostics()
        self.last_eval = "-"
        self.t_train = 0.0
        self.on_evaluate: Callable[[], None] = lambda: None
        self.on_checkpoint: Callable[[], Any] = lambda: None
        self.progress_file: Path | None = None
        self.env_steps_total = 0
        self._progress_written = 0.0

    def evaluate(self) -> None:
        self.on_evaluate()

    def checkpoint(self) -> None:
        self.on_checkpoint()

    def events(self, events: list[Event]) -> None:
        for e in events:
            self.diag.on_event(e)
        n = sum(isinstance(e, StepRecord) for e in events)
        if self.progress_file is not None and n and time.monotonic() - self._progress_written >= PROGRESS_FILE_SECONDS:
            self._write_progress()
        if self.bar is not None and n:
            s = self.loop.stats
            self.bar.update(n)
            self.bar.set_postfix_str(
                f"takeovers {s.takeovers} attn {human_involvement(s, self.human_gated) / max(1, s.env_steps):.2f} "
                f"eval {self.last_eval}",
                refresh=False,
            )

    def _write_progress(self) -> None:
        self._progress_written = time.monotonic()
        assert self.progress_file is not None
        tmp = self.progress_file.with_name(self.progress_file.name + ".tmp")
        tmp.write_text(json.dumps({"env_step": self.loop.stats.env_steps, "env_steps": self.env_steps_total}))
        os.replace(tmp, self.progress_file)  # a reader on another process never sees half a file

    def log(self, env_step: int, stats: dict[str, float]) -> None:
        s_ = self.loop.stats
        known = {k: round(v, 5) for k, v in stats.items() if k in TRAIN_LOG_FIELDS}
        other = {k: round(v, 5) for k, v in stats.items() if k not in TRAIN_LOG_FIELDS}
        self.writer.writerow({
            "env_step": s_.env_steps,
            "wall_seconds": round(time.perf_counter() - self.t_start, 2),
            "attention_rate": human_involvement(s_, self.human_gated) / max(1, s_.env_steps),
            "takeovers": s_.takeovers,
            "train_safety_cost": s_.total_cost,
            "episodes": s_.episodes_done,
            **self.diag.row(s_),
            **known,
            "other_stats": json.dumps(other) if other else "",
        })
        self.fh.flush()
        self.diag.write_takeovers(self.out / "takeovers.csv", append=True)


def fill_prior_data(env: Any, participant: Any, d_l: Any, episodes: int) -> dict[str, Any]:
    """Option ``prior_expert_episodes``: ``episodes`` episodes of the participant's reference expert
    (``prior_policy()``: RLIF's fixed judge) on the training split, into D_l at r = 0, done = terminated.

    RLIF's reference pre-fills its replay buffer with 10-50 expert trajectories at reward 0 (pd-perry/RLIF
    ``examples/train_rlif_main.py``, ``dataset_dir``; D4RL expert data there, the judge's own episodes
    here). These env steps are not the run's: the step count and every schedule start after them.
    """
    if not hasattr(participant, "prior_policy"):
        raise ConfigError(f"options.prior_expert_episodes: participant {participant.name!r} has no reference "
                          "expert to collect prior data with (a MuJoCo participant has)")
    act = participant.prior_policy()
    steps, returns = 0, []
    for _ in range(episodes):
        obs, done, ret = np.asarray(env.reset(), np.float32), False, 0.0
        while not done:
            a = np.asarray(act(obs), np.float32)
            res = env.step(a)
            d_l.append(obs=obs, actions=a, rewards=0.0, next_obs=res.obs, dones=float(res.terminated))
            obs, done, ret, steps = np.asarray(res.obs, np.float32), bool(res.done), ret + float(res.reward), steps + 1
        returns.append(ret)
    return {"episodes": episodes, "transitions": steps, "mean_return": float(np.mean(returns))}


def _with_normalized(summary: dict[str, Any], env: Any) -> dict[str, Any]:
    """An evaluation summary with its D4RL-normalised return and std where the env defines them (MuJoCo).

    The normalisation is affine, so the mean of the normalised returns is the normalised mean and the
    std scales by 100 / (expert - random)."""
    score = getattr(env, "normalized_score", None)
    if score is None:
        return summary
    mean = score(summary["episodic_return"])
    scale = score(1.0) - score(0.0)
    std = summary["episodic_return_std"]  # None for one episode (the sample std needs two)
    return {**summary, "normalized_return": mean, "normalized_return_std": None if std is None else std * scale}


def _check_participant_env(participant: Any, env: Any) -> None:
    """A participant made for one task (its expert's ``env_id``) refuses to run on another."""
    wanted = getattr(participant, "env_id", None)
    have = getattr(env, "gym_id", None)
    if wanted is not None and wanted != have:
        raise ConfigError(
            f"participant {participant.name!r} is an expert for {wanted}, but the environment is "
            f"{have or 'MetaDrive'}; choose a protocol with [environment] kind = \"mujoco\", gym_id = \"{wanted}\""
        )
    if wanted is None and have is not None and not getattr(participant, "interactive", False):
        raise ConfigError(f"participant {participant.name!r} drives MetaDrive, but the environment is {have}; "
                          "choose a participant for that task (agsa/participants/mujoco_profiles.toml)")


def _participant_alone(spec: SimulationSpec, run: RunConfig, score: Callable[[], EvalSummary]) -> dict[str, Any]:
    """The participant's test scores, from ``spec.participant_alone_cache`` when it matches."""
    key = json.loads(json.dumps(_jsonable({
        "participant": spec.participant,
        "seed": spec.seed,
        "episodes": run.participant_episodes,
        "env_config": asdict(spec.env_cfg),
        "std_ddof": table4.STD_DDOF,  # scores cached with the population std before (ddof 0) are rescored
    })))
    path = spec.participant_alone_cache
    cached: Any = None
    if path is not None and path.exists():
        try:
            cached = json.loads(path.read_text())
        except (OSError, ValueError):
            cached = None
        if isinstance(cached, dict) and cached.get("key") == key:
            log.info("participant-alone scores reused from %s", path)
            return cached["summary"]
    summary = score().as_dict()
    if path is not None and path.exists() and not (isinstance(cached, dict) and {"key", "summary"} <= set(cached)):
        # Never overwrite a file that is not such a cache (main.py simulate refuses it up front, issue 25).
        log.warning("%s is not a participant-alone cache; the scores were not stored there", path)
    elif path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"key": key, "summary": _jsonable(summary)}, indent=2) + "\n")
        os.replace(tmp, path)  # atomic: a parallel cell never reads half a file
    return summary


def _progress(spec: SimulationSpec, initial: int) -> Any:
    if not spec.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=spec.env_steps, initial=initial, unit="step", desc=f"{spec.condition}/{spec.participant}")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x
