"""Typed configuration with the paper's defaults (Table 7) in one place.

Every other module takes one of these frozen dataclasses; no hyperparameter is
repeated as a literal elsewhere. The study protocol (app/core/protocol.py) maps
its TOML fields onto these classes, so a lab changes a default in a protocol
file, never in code.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

from agsa.errors import ConfigError


@dataclass(frozen=True)
class MapBlock:
    """A block of procedurally generated MetaDrive maps: seeds [start_seed, start_seed + num_scenarios)."""

    start_seed: int
    """First map seed of the block."""
    num_scenarios: int
    """Number of consecutive map seeds."""
    traffic_density: float = 0.05
    """Vehicles per 10 m of lane (SafeMetaDriveEnv default 0.05)."""
    accident_prob: float = 0.8
    """Probability of a static obstacle block on each road segment (SafeMetaDriveEnv default)."""

    @property
    def seeds(self) -> range:
        return range(self.start_seed, self.start_seed + self.num_scenarios)

    def overlaps(self, other: MapBlock) -> bool:
        return max(self.seeds.start, other.seeds.start) < min(self.seeds.stop, other.seeds.stop)


@dataclass(frozen=True)
class EnvConfig:
    """The environment: MetaDrive (the app's, the default) or a Gymnasium MuJoCo task (paper §4.1).

    For ``kind = "mujoco"`` the map blocks are blocks of reset seeds (the initial-state noise of
    ``env.reset(seed=...)``): training episodes draw from ``train_maps``, the learner alone is
    evaluated on ``test_maps`` in order, as on MetaDrive; traffic and accident settings are unused.
    """

    kind: Literal["metadrive", "mujoco"] = "metadrive"
    """Which simulator: MetaDrive's SafeMetaDriveEnv, or the Gymnasium MuJoCo task ``gym_id``."""
    gym_id: str = "Hopper-v5"
    """Gymnasium id of the MuJoCo task (kind = "mujoco" only; Table 1: Hopper, Walker2d, HalfCheetah)."""
    train_maps: MapBlock = field(default_factory=lambda: MapBlock(100, 50, traffic_density=0.06))
    """Training map block (PVP/HACO convention: seeds 100-149)."""
    test_maps: MapBlock = field(default_factory=lambda: MapBlock(1000, 50, traffic_density=0.05))
    """Held-out test map block (seeds 1000-1049), disjoint from the training maps."""
    horizon: int = 1000
    """Maximum control steps per episode (SafeMetaDriveEnv default; also Gymnasium's MuJoCo time limit)."""
    frame_size: tuple[int, int] = (400, 400)
    """Top-down frame size in pixels for the simulation view."""
    control_dt: float = 0.1
    """Seconds of simulated time per control step (MetaDrive: 0.1 s)."""
    use_3d_if_available: bool = True
    """Use the 3-D chase view when MetaDrive's assets are installed."""

    def __post_init__(self) -> None:
        if self.kind not in ("metadrive", "mujoco"):
            raise ConfigError(f"environment kind must be 'metadrive' or 'mujoco', got {self.kind!r}")
        for name in ("train_maps", "test_maps"):
            block = getattr(self, name)
            if block.num_scenarios < 1:
                raise ConfigError(f"{name}.num_scenarios must be at least 1, got {block.num_scenarios}")
            if block.start_seed < 0:
                raise ConfigError(f"{name}.start_seed must be >= 0, got {block.start_seed}")
        if self.train_maps.overlaps(self.test_maps):
            tr, te = self.train_maps.seeds, self.test_maps.seeds
            raise ConfigError(
                f"training maps {tr.start}-{tr.stop - 1} overlap test maps {te.start}-{te.stop - 1}; "
                "the two blocks must be disjoint"
            )


@dataclass(frozen=True)
class LearnerConfig:
    """The learning agent pi_l (Table 7 'Common')."""

    algo: Literal["td3", "sac"] = "td3"
    """TD3 is the paper's choice for MetaDrive; SAC for MuJoCo."""
    batch_size: int = 256
    """Minibatch size."""
    lr: float = 3e-4
    """Adam learning rate for actor and critics."""
    weight_decay: float = 1e-3
    """L2 weight decay (AdamW-style decoupled)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of every MLP."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    policy_delay: int = 2
    """TD3: actor and targets update every policy_delay critic updates."""
    target_noise: float = 0.2
    """TD3 target policy smoothing noise std."""
    noise_clip: float = 0.5
    """TD3 target noise clip."""
    exploration_noise: float = 0.1
    """TD3 Gaussian exploration noise std while acting."""
    learning_starts: int = 256
    """No update before the buffer holds this many transitions."""
    buffer_size: int = 200_000
    """Replay capacity."""
    sac_alpha: float | None = None
    """SAC entropy coefficient; None tunes it automatically."""


@dataclass(frozen=True)
class GateConfig:
    """The gating agent Q_g(s, a_g), a_g in {0, 1} (paper §3.2)."""

    lr: float = 3e-4
    batch_size: int = 256
    weight_decay: float = 1e-3
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99
    tau: float = 0.005
    """Target network Polyak factor (paper: 0.005)."""
    learning_starts: int = 256
    buffer_size: int = 200_000
    eval_centred: bool = False
    """Option (not in the paper): map I(s_t) in {0,1} to {-1,+1} so an unneeded takeover is penalised
    (the same as ``unneeded_cost = 1``)."""
    unneeded_cost: float = 0.0
    """Option (not in the paper): r_g of a takeover judged unneeded is -unneeded_cost instead of 0
    (I(s_t) = 1 still earns +1); 0 = paper. Ignored when ``eval_centred`` is set."""
    missed_takeover_penalty: float = 0.0
    """Option (not in the paper): r_g of the gate's a_g = 0 transition whose learner step was a failure
    (a crash or leaving the road: a needed takeover missed) is lowered by this; 0 = paper (a crash
    under agent control costs the gate nothing, so a gate whose takeovers cost prefers the crash)."""
    epsilon_start: float = 0.0
    """Option (not in the paper): epsilon-greedy exploration of the gate, start value."""
    epsilon_end: float = 0.0
    explored_takeover_penalises_learner: bool = False
    """With epsilon-greedy exploration: does a takeover the gate took at random (not by Eq. 1) give the
    learner r_pi = -1 and end its trajectory? False: r_pi = 0 and the trajectory is cut, not ended
    (bootstrapped), because a coin flip says nothing about the learner's action. Irrelevant at epsilon 0."""
    epsilon_decay_steps: int = 10_000
    """Linear decay length of epsilon in environment steps."""
    q_init_bias: float = 0.0
    """Initial bias of Q_g(s,1) - Q_g(s,0) head; negative starts the gate reluctant to intervene."""
    takeover_budget: float = 0.0
    """Option (not in the paper): besides Eq. 1, Q_g(s,1) - Q_g(s,0) must be in the top
    `takeover_budget` fraction of the gate's last `budget_window` decisions; 0 = off (paper)."""
    budget_window: int = 1000
    """Decisions over which the takeover budget's quantile is taken."""


@dataclass(frozen=True)
class RewardModelConfig:
    """The preference reward model r_psi(s, a) trained with Bradley-Terry (Eq. 2-3)."""

    lr: float = 3e-4
    batch_size: int = 64
    weight_decay: float = 1e-3
    hidden: tuple[int, ...] = (256, 256)
    output_bound: float = 1.0
    """r_psi is squashed by tanh into [-bound, bound] so segment sums stay comparable."""
    buffer_size: int = 20_000


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the baseline conditions and ablations (paper §4, Appendix C.2, Table 7)."""

    ensemble_size: int = 5
    """EnsembleDAgger / ThriftyDAgger: number of BC policies in the ensemble."""
    ensemble_warmup_samples: int = 256
    """Ensemble gate: until the members have trained on this many participant steps it hands over at every
    agent step (ThriftyDAgger starts from BC on offline demonstrations; here the participant provides them)."""
    fp_threshold: float = 0.5
    """Failure prediction: the gate asks for a takeover when p(takeover | s, a) exceeds this."""
    fp_recon_weight: float = 1.0
    """Failure prediction learner: weight of the next-state reconstruction loss beside imitation."""
    fp_latent_dim: int = 64
    """Failure prediction learner: width of the latent state the dynamics head reconstructs from."""
    dagger_switch_prob: float = 0.25
    """DAgger: probability, at each agent step, of a random switch to a T-step participant segment."""
    pvp_q_bound: float = 1.0
    """PVP: proxy values, +bound for the participant's action and -bound for the agent's at takeovers."""
    pvp_balanced_sampling: bool = True
    """PVP: half of each batch from the takeover buffer, half from the agent buffer (pvp_td3.py)."""
    pvp_stop_td_at_takeover_start: bool = True
    """PVP: drop the TD term on the transition where a takeover starts (pvp_td3.py default)."""
    rlif_train_on_human: bool = True
    """RLIF: the off-policy learner also trains on the participant's transitions (reward 0)."""


@dataclass(frozen=True)
class AGSAConfig:
    """Algorithm 1 and its ablation switches (paper §3.5, Table 2, Table 3)."""

    takeover_steps: int = 4
    """T: control steps the participant drives per takeover."""
    pref_reward_ratio: float = 0.03
    """lambda: weight of the preference reward in r_g."""
    use_eval_feedback: bool = True
    """False = 'AGSA w/o evaluative feedback' (I removed from r_g)."""
    use_pref_feedback: bool = True
    """False = 'AGSA w/o preference feedback' (lambda term removed)."""
    rpsi_as_rpi: bool = False
    """True = 'AGSA w/ r_psi as r_pi' (learner trained on r_psi instead of -1/0)."""
    failure_as_takeover: bool = False
    """Option (not in the paper): r_pi = -1 on the learner's transition that ends an episode in failure
    (terminated, not success; a timeout is not a failure), as on one before a takeover; False = paper (0)."""
    learner_continues_through_takeover: bool = False
    """Option (not in the paper's reading we keep as default): the learner's r_pi = -1 transition before a
    takeover leads to s_{t+k}, where control returns, and is bootstrapped there (done only if the episode
    terminated), instead of ending the learner's trajectory at s_t. With the trajectory ended, every stretch
    that ends in a takeover is worth -gamma^k, between -0.99 and -0.82 for k = 1..20: a learner that stands
    still and one that drives differ by little. Continuing counts every takeover, so the rate of takeovers
    is what the learner minimises (paper §3.3: "agent control will resume at s_{t+T}")."""
    learner_bc_weight: float = 0.0
    """Option (not in the paper): weight of an extra actor step imitating the participant's actions in D_h
    (TD3 learner, behaviour cloning beside the r_pi objective); 0 = off (paper: no learning from D_h)."""
    ensemble_threshold: float = 0.01
    """EnsembleDAgger action-variance threshold (Table 7, MetaDrive)."""
    updates_per_step: float = 1.0
    """Gradient updates of each network per environment step in the headless runner."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    gating: GateConfig = field(default_factory=GateConfig)
    reward_model: RewardModelConfig = field(default_factory=RewardModelConfig)
    baselines: BaselineConfig = field(default_factory=BaselineConfig)


@dataclass(frozen=True)
class RunConfig:
    """The headless runner (agsa/runner.py, `main.py simulate` and `demo`): schedule and bookkeeping."""

    eval_every: int = 5000
    """Evaluate the learner alone on the test maps every this many env steps (at the next episode end)."""
    eval_episodes: int = 5
    """Test episodes per intermediate evaluation."""
    final_eval_episodes: int = 20
    """Test episodes of the final evaluation (the metrics.json 'test' block)."""
    participant_episodes: int = 20
    """Test episodes of the simulated participant driving alone ('participant_alone')."""
    publish_every: int = 1
    """Env steps between weight copies from the trainer to the acting side."""
    checkpoint_every: int = 0
    """Env steps between checkpoints (at the next episode boundary); 0 = only at the end."""
    demo_env_steps: int = 1500
    """Length of `main.py demo`."""
    demo_eval_episodes: int = 3
    """Test episodes of each evaluation in `main.py demo`."""


def with_overrides(cfg: Any, overrides: dict[str, Any], path: str = "") -> Any:
    """Return a copy of a (nested) frozen dataclass with fields replaced from a dict.

    Unknown keys raise ConfigError naming the full dotted path.
    """
    known = {f.name: f for f in fields(cfg)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        where = f"{path}{key}"
        if key not in known:
            raise ConfigError(f"unknown setting '{where}'")
        current = getattr(cfg, key)
        if hasattr(current, "__dataclass_fields__") and isinstance(value, dict):
            changes[key] = with_overrides(current, value, where + ".")
        elif isinstance(current, tuple) and isinstance(value, list):
            changes[key] = tuple(value)
        else:
            changes[key] = value
    return replace(cfg, **changes)
