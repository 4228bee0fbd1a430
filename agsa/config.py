"""Typed configuration with the paper's defaults (Table 7) in one place.

Every other module takes one of these frozen dataclasses; no hyperparameter is
repeated as a literal elsewhere. The study protocol (app/core/protocol.py) maps
its TOML fields onto these classes, so a lab changes a default in a protocol
file, never in code.

AGSAConfig is in named groups: the paper's parameters (``algorithm``: T and lambda;
the three networks ``learner``, ``gating``, ``reward_model``, whose optimiser and
network settings are one NetworkConfig each), the ablation switches of Table 2
(``ablations``), the options not in the paper (``options``, all off by default) and
the scheduling knobs (``schedule``). Every field's docstring says where the paper has
it, or that it is not in the paper and why.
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


TERMINATION_RULES = ("metadrive", "pvp-reference")
"""EnvConfig.termination's values."""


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
    termination: Literal["metadrive", "pvp-reference"] = "metadrive"
    """MetaDrive's out-of-road rule, which also ends the episode and costs 1: "metadrive" = MetaDrive 0.4.3's own
    (off the lane, or touching a continuous line, or the sidewalk); "pvp-reference" = PVP's (off the lane, or the
    sidewalk, or out of the route: metadriverse/pvp human_in_the_loop_env.py l. 15 and 89-94)."""
    test_horizon: int | None = None
    """Maximum control steps of a held-out test episode; None = ``horizon``. PVP's evaluation: 1500
    (metadriverse/pvp pvp/utils/train_eval_config.py l. 1)."""

    @property
    def split_horizon(self) -> dict[str, int]:
        """Episode limit of each split: ``horizon`` for training, ``test_horizon`` (or ``horizon``) for testing."""
        return {"train": self.horizon, "test": self.horizon if self.test_horizon is None else self.test_horizon}

    def __post_init__(self) -> None:
        if self.kind not in ("metadrive", "mujoco"):
            raise ConfigError(f"environment kind must be 'metadrive' or 'mujoco', got {self.kind!r}")
        if self.termination not in TERMINATION_RULES:
            raise ConfigError(f"environment termination must be one of {TERMINATION_RULES}, got {self.termination!r}")
        if self.test_horizon is not None and self.test_horizon < 1:
            raise ConfigError(f"environment test_horizon must be at least 1, got {self.test_horizon}")
        if self.kind == "mujoco" and (self.termination != "metadrive" or self.test_horizon is not None):
            raise ConfigError("environment termination and test_horizon are MetaDrive's settings; a MuJoCo task "
                              "ends at its own termination and at horizon")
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
class NetworkConfig:
    """An MLP, its AdamW optimiser and its replay buffer: the settings every network shares.

    Defined once here; each network's group (LearnerConfig, GateConfig, RewardModelConfig) is one of
    these. The paper gives one set for all of them (Table 7 'Common').
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the MLP (Table 7 'Common': hidden dims (256, 256))."""
    lr: float = 3e-4
    """Adam learning rate (Table 7 'Common': 3e-4)."""
    weight_decay: float = 1e-3
    """Weight decay, decoupled as in AdamW (Table 7 'Common': 1e-3; 'AdamW' is our reading, BENCHMARKS.md)."""
    batch_size: int = 256
    """Minibatch size (Table 7 'Common': 256)."""
    buffer_size: int = 200_000
    """Replay capacity of the network's buffer (not in the paper: Table 7 gives none; larger than any run here)."""


@dataclass(frozen=True)
class TDNetworkConfig(NetworkConfig):
    """A network trained by temporal differences (the learner's critics, the gate's Q_g): + discount,
    target networks and a warm-up."""

    gamma: float = 0.99
    """Discount factor gamma (Table 7 'Common')."""
    tau: float = 0.005
    """Polyak factor of the target networks (Table 7 'Common': tau for target network update 0.005)."""
    learning_starts: int = 256
    """No update before the buffer holds this many transitions (not in the paper: one batch)."""


@dataclass(frozen=True)
class LearnerConfig(TDNetworkConfig):
    """The learning agent pi_l (paper §3.3): its network (Table 7 'Common') and its algorithm's own settings."""

    algo: Literal["td3", "sac"] = "td3"
    """TD3 is the paper's choice for MetaDrive; SAC for MuJoCo."""
    policy_delay: int = 2
    """TD3: actor and targets update every policy_delay critic updates (TD3's default; not in Table 7)."""
    target_noise: float = 0.2
    """TD3 target policy smoothing noise std (TD3's default; not in Table 7)."""
    noise_clip: float = 0.5
    """TD3 target noise clip (TD3's default; not in Table 7)."""
    exploration_noise: float = 0.1
    """TD3 Gaussian exploration noise std while acting (TD3's default; not in Table 7)."""
    critic_layer_norm: bool = False
    """LayerNorm in the twin critics' hidden layers (not in the paper; RLPD's critic, Ball et al. 2023, which the
    paper uses to train its experts). Off: Table 7's plain MLP. For the learner's sample efficiency at more updates
    per env step (BENCHMARKS.md, "The learner's sample efficiency")."""
    sac_alpha: float | None = None
    """SAC entropy coefficient; None tunes it automatically (SAC's default; not in Table 7)."""
    sac_backup_entropy: bool = True
    """Not in the paper (Table 7 has none of SAC's settings). SAC: the critic target includes -alpha log pi(a'|s') (SAC/CleanRL); False drops it (RLPD, RLIF's
    ``configs/rlpd_config.py`` l. 36, ``agents/rlpd.py`` l. 329)."""
    sac_target_entropy_scale: float = 1.0
    """Not in the paper. SAC's alpha tuning aims at entropy -scale * |A|: 1 = SAC/CleanRL's -|A|; RLPD 0.5 (``agents/rlpd.py`` l. 160)."""
    sac_policy_delay: int = 1
    """Not in the paper. SAC: actor and alpha step once every this many critic steps (1 = CleanRL); RLPD steps them once per env step
    after its ``utd_ratio`` critic steps (``agents/rlpd.py`` l. 365-376): set it to options.learner_updates_per_step."""
    critic_ensemble_size: int = 2
    """Not in the paper (Table 7: the plain twin critic). N critics in one batched network (nets.EnsembleCritic): 2 = TD3/SAC's twin; RLPD 10 (``configs/rlpd_config.py``
    l. 44)."""
    critic_target_subset: int = 2
    """Not in the paper. M: the critic target is the min over M members drawn at random (without replacement) each update, M = N
    draws nothing (the twin's min of both); RLPD 2 (``configs/rlpd_config.py`` l. 45, ``agents/rlpd.py`` l. 312-325)."""
    critic_actor_mean: bool = False
    """Not in the paper. SAC: the actor maximises the mean of the N critics (RLPD, ``agents/rlpd.py`` l. 275) instead of their min
    (SAC/CleanRL's twin); TD3's actor reads Q_1 either way."""
    critic_precision: Literal["float32", "bfloat16"] = "float32"
    """Not in the paper, not in RLPD. The arithmetic of the critics' hidden layers (matmuls, LayerNorm, ReLU):
    ``bfloat16`` runs them in bfloat16 (the weights, their gradients, the optimiser and the output layer stay
    float32): RLPD's 10 x (3 x 256) critic update 1.69x faster on a CPU with AMX/AVX-512 bf16 (BENCHMARKS.md,
    "bfloat16 critics"); values then differ from float32 by about 1 %. Off by default: a run's results are
    comparable only with runs at the same precision."""


@dataclass(frozen=True)
class GateConfig(TDNetworkConfig):
    """The gating agent's Q_g(s, a_g), a_g in {0, 1} (paper §3.2; trained by double DQN here, "standard value-based
    RL methods" in the paper), with Table 7's 'Common' settings. Its options (not in the paper) are in OptionsConfig."""


@dataclass(frozen=True)
class RewardModelConfig(NetworkConfig):
    """The preference reward model r_psi(s, a) trained with Bradley-Terry (paper §3.2, Eq. 2-3)."""

    batch_size: int = 64
    """Minibatch of segment pairs (not in the paper: we read Table 7's 'Common' 256 as the RL networks' batch of
    transitions; D_p holds one pair per takeover, far fewer than D_l or D_g hold transitions)."""
    buffer_size: int = 20_000
    """Capacity of D_p in segment pairs (not in the paper)."""
    output_bound: float = 1.0
    """r_psi is squashed by tanh into [-bound, bound] so segment sums stay comparable (not in the paper,
    which leaves r_psi unbounded; BENCHMARKS.md, departures)."""


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the baseline conditions and ablations (paper §4, Appendix C.2, Table 7)."""

    ensemble_threshold: float = 0.01
    """EnsembleDAgger: the gate hands over when the ensemble's action variance exceeds this (Table 7,
    'Uncertainty Threshold', MetaDrive: 0.01)."""
    ensemble_size: int = 5
    """EnsembleDAgger / ThriftyDAgger: number of BC policies in the ensemble (not in the paper)."""
    ensemble_warmup_samples: int = 256
    """Ensemble gate: until the members have trained on this many participant steps it hands over at every
    agent step (not in the paper: ThriftyDAgger starts from BC on offline demonstrations; here the participant
    provides them)."""
    fp_threshold: float = 0.5
    """Failure prediction: the gate asks for a takeover when p(takeover | s, a) exceeds this (not in the paper)."""
    fp_recon_weight: float = 1.0
    """Failure prediction learner: weight of the next-state reconstruction loss beside imitation (the paper's
    Appendix C.2 names the loss, not its weight)."""
    fp_latent_dim: int = 64
    """Failure prediction learner: width of the latent state the dynamics head reconstructs from (not in the
    paper)."""
    dagger_switch_prob: float = 0.25
    """DAgger: probability, at each agent step, of a random switch to a T-step participant segment (Appendix C.2:
    "random control switches"; the probability is not in the paper)."""
    pvp_q_bound: float = 1.0
    """PVP: proxy values, +bound for the participant's action and -bound for the agent's at takeovers
    (the paper's Appendix C.2: "close to +1 on human generated samples and close to -1 on agent generated")."""
    pvp_balanced_sampling: bool = True
    """PVP: half of each batch from the takeover buffer, half from the agent buffer (PVP's pvp_td3.py; not in
    the paper)."""
    pvp_stop_td_at_takeover_start: bool = True
    """PVP: drop the TD term on the transition where a takeover starts (PVP's pvp_td3.py default; not in the
    paper)."""
    rlif_train_on_human: bool = True
    """RLIF: the off-policy learner also trains on the participant's transitions, reward 0 (not in the paper,
    whose RLIF uses offline reference data, Appendix C.2)."""
    pvp_proxy_averaging: Literal["reference", "per-sample"] = "reference"
    """PVP: "reference" = metadriverse/pvp pvp_td3.py l. 112-119, mean(I * mse_loss(Q, +-B)) with the MSE already a
    batch mean, so every sample is pulled to +B and -B, weighted by the batch's share of takeover steps;
    "per-sample" = the PVP paper's E[I * (Q - B)^2], only takeover samples pulled (this harness before issue 26).
    Not in the AGSA paper."""
    pvp_full_buffers_only: bool = True
    """PVP: a buffer is sampled only once it holds more than one batch (pvp_td3.py l. 71-80): both -> half each,
    one -> the whole batch from it, neither -> no update; False: half-half from the first takeover sample. Not in the
    paper."""
    pvp_random_warmup_steps: int = 100
    """PVP: the agent's first this many actions (agent steps) are uniform in [-1, 1]^2, as SB3's warm-up under
    the reference's ``learning_starts=100`` (train_pvp_metadrive.py l. 79); 0 = none. Not in the paper."""
    gail_demo_steps: int = 30_000
    """GAIL: the participant drives the first this many env steps (the expert demonstrations, Table 4's 30K
    human involvement, Table 4), the agent every step after; not monitored after that."""
    gail_reward: Literal["gail", "logit"] = "gail"
    """GAIL: the learner's reward from D(s, a) = P(expert): "gail" = -log(1 - D) (Ho & Ermon 2016's cost log D
    with D read as P(agent)), always positive; "logit" = log D - log(1 - D) (AIRL / DAC), signed. Not in the paper."""
    gail_grad_penalty: float = 10.0
    """GAIL: weight of the discriminator's one-centred gradient penalty on expert-agent interpolates (not in Ho &
    Ermon; WGAN-GP's 10, which off-policy GAIL (DAC, Kostrikov et al. 2019) adds against an overfit discriminator);
    0 = plain BCE (agsa/baselines/gail.py says what each did on a toy). Not in the paper."""
    bcva_goal: Literal["success", "termination", "last_step"] = "success"
    """BCVA: the goal-reaching reward (the paper's Appendix C.2): 'success' +1 where the episode reaches its goal (MetaDrive:
    the route's last checkpoint), 'termination' -1 where a trajectory terminates (Hopper, Walker2d), 'last_step'
    the env reward of an episode's last step (HalfCheetah, which never terminates). agsa/baselines/bcva.py."""
    bcva_gamma: float = 0.999
    """BCVA: discount of the goal value (not in either paper). 0.999 keeps a 1000-step episode's goal visible from
    its start (0.999**1000 = 0.37; 0.99**1000 = 4e-5): MetaDrive's +1 at the route's end and HalfCheetah's last
    reward. Hopper and Walker2d use 0.99 (their protocols): a fall then weighs -0.99**k, k steps ahead."""
    bcva_threshold: float = 0.3
    """BCVA: the gate hands over when V(s) < this (not in either paper). MetaDrive ('success', gamma 0.999): a
    value below 0.3 is below that of arriving in 1000 steps for sure (0.37). The MuJoCo protocols set their own."""
    bcva_value_weight: float = 1.0
    """BCVA: weight of the value's TD loss beside the BC loss in the joint update (not in either paper)."""


@dataclass(frozen=True)
class AlgorithmConfig:
    """Algorithm 1's own parameters (Table 7 'AGSA'; the paper keeps them the same in every environment)."""

    takeover_steps: int = 4
    """T: control steps the participant drives per takeover (Table 7 'Human Intervention Steps T': 4; §3.2)."""
    pref_reward_ratio: float = 0.03
    """lambda: weight of the preference reward in r_g (Table 7 'Reward Balancing Ratio': 0.03; §3.2, r_g)."""


@dataclass(frozen=True)
class AblationConfig:
    """The switches of the paper's ablations of AGSA's feedback (Table 2); all on = AGSA."""

    use_eval_feedback: bool = True
    """False = 'AGSA w/o evaluative feedback': I(s_t) removed from r_g (Table 2)."""
    use_pref_feedback: bool = True
    """False = 'AGSA w/o preference feedback': the lambda sum r_psi term removed from r_g (Table 2)."""
    rpsi_as_rpi: bool = False
    """True = 'AGSA w/ r_psi as r_pi': the learner trained on r_psi instead of r_pi = -1/0 (Table 2)."""


@dataclass(frozen=True)
class OptionsConfig:
    """Options not in the paper, each off by default (off = the paper's AGSA). Each was added to make the
    gate selective or give the learner something to learn from; BENCHMARKS.md measures each
    ("The gate's incentives", "AGSA learns to drive"), and condition ``agsa-selective`` combines some."""

    # -- the gate's reward r_g
    eval_centred: bool = False
    """Not in the paper: map I(s_t) in {0,1} to {-1,+1} so an unneeded takeover is penalised (the same as
    ``unneeded_cost = 1``). Why: with I in {0, 1} a takeover never costs the gate anything."""
    unneeded_cost: float = 0.0
    """Not in the paper: r_g of a takeover judged unneeded is -unneeded_cost instead of 0 (I(s_t) = 1 still
    earns +1); 0 = paper. Ignored when ``eval_centred`` is set. Why: a milder ``eval_centred``."""
    missed_takeover_penalty: float = 0.0
    """Not in the paper: r_g of the gate's a_g = 0 transition whose learner step was a failure (a crash or
    leaving the road: a needed takeover missed) is lowered by this; 0 = paper. Why: a crash under agent
    control costs the gate nothing, so a gate whose takeovers cost prefers the crash."""
    # -- the gate's exploration
    epsilon_start: float = 0.0
    """Not in the paper: epsilon-greedy exploration of the gate's action, start value; 0 = paper. Why: a gate
    that stopped asking never learns where asking pays."""
    epsilon_end: float = 0.0
    """Not in the paper: epsilon after ``epsilon_decay_steps`` (the floor it stays at)."""
    epsilon_decay_steps: int = 10_000
    """Not in the paper: linear decay length of epsilon in environment steps."""
    explored_takeover_penalises_learner: bool = False
    """Not in the paper (with epsilon > 0 only): does a takeover the gate took at random (not by Eq. 1) give
    the learner r_pi = -1 and end its trajectory? False: r_pi = 0 and the trajectory is cut, not ended
    (bootstrapped), because a coin flip says nothing about the learner's action. Irrelevant at epsilon 0."""
    q_init_bias: float = 0.0
    """Not in the paper: initial bias of the Q_g(s,1) - Q_g(s,0) head; 0 = paper. Why: optimism (positive)
    keeps an untrained gate asking; negative starts it reluctant to intervene."""
    bootstrap_heads: int = 0
    """Not in the paper: exploration by the gate's own uncertainty. With K >= 2, Q_g has K heads with
    randomized priors (nets.BootstrappedQ); each head learns from a random half of every minibatch and the
    gate acts by Eq. 1 on one head, drawn anew every ``bootstrap_switch_every`` decisions (Thompson
    sampling); 0 = one Q_g (paper). Why: the issue's "uncertainty, e.g. a bootstrapped Q_g" instead of
    epsilon: the heads disagree where the gate has no data, so it asks there and not elsewhere."""
    bootstrap_prior_scale: float = 1.0
    """Not in the paper: weight of each head's fixed random prior network (Osband et al. 2018 use 1-3 at
    reward scale 1; r_g is of scale 1 here)."""
    bootstrap_mask_p: float = 0.5
    """Not in the paper: probability that a head trains on a given minibatch transition (the bootstrap mask)."""
    bootstrap_switch_every: int = 100
    """Not in the paper: gate decisions per drawn head, about one training episode here (~90 control steps),
    so a head's view of "ask here" is followed long enough to see where it leads."""
    gate_sees_action: bool = False
    """Not in the paper (its Q_g(s, a_g) sees the state only, §3.2): the gate's input is s_t with the learning
    agent's proposed action at s_t appended, Q_g(s_t, a_t^pi, a_g); in D_g the next state carries the learner's
    mean action there. Why: the participant judges the learner's action ("was this takeover needed" compares it
    with the expert's), and a gate that sees only s can learn only how often the learner is bad there (in
    RLIF's reference protocol its takeovers had precision 0.51 against a base rate of 0.41, BENCHMARKS.md)."""
    gate_contrast_participant_action: bool = False
    """Not in the paper (needs ``gate_sees_action``): at every takeover D_g gets a second row beside
    (s_t, a_t^pi, 1) and the participant's answer: (s_t, a_t^h, 1), a_t^h the participant's own first action at
    s_t, answered "not needed", with the same segment, next state and r_psi terms - once the gate takes over the
    participant drives whatever the learner proposed, so only I(s_t) depends on the proposed action. Why: the gate's
    labels sit at the learner's action only, one per state, and every learned gate orders a state's actions little
    better than chance (within-state rank correlation with the judge 0.15-0.30, BENCHMARKS.md "Do the gates rank a
    state's actions as the judge does?"); the pair says at the same state which action was the bad one, the contrast
    RLIF's judge draws (a_l against a_ref) and PVP's +1/-1 draw. It assumes the participant would not call its own
    action needed, as PVP's +1 does; on hopper-medium-rlif the judge calls 0.30 of the medium expert's samples
    needed (docs/results/judge-mujoco/), so some of these rows are wrong."""
    gate_oracle: bool = False
    """Not in the paper, a diagnostic: the participant's own takeover decision (``wants_takeover``: on the
    MuJoCo reference participant its judge and its 95/5 coin, RLIF's rule) replaces Eq. 1 at every decision;
    Q_g still trains on D_g and its tendency is still logged, and everything after the decision (D_l's
    writes, the questions, D_g, r_psi) is AGSA's. Why: it separates *which* actions a trained gate takes over
    from the rest of AGSA's path (BENCHMARKS.md, "Is the gate's recall what stops AGSA's learner?")."""
    gate_oracle_until: int = 0
    """Not in the paper, a diagnostic: ``gate_oracle`` for the env steps before this one, the gate's own Eq. 1
    from it on (a hand-over); 0 = off. Why: with the participant's decisions AGSA's learner path learns
    (agsa-selective-oracle-gate, 95.9 at 50K) and with a learned gate it does not, though that gate's precision
    and recall at the end are ones that random lapses show to be enough; handing a learner that already walks
    to the gate, trained all along on the same data, separates "the gate cannot start the learning" from "its
    decisions undo a learner that walks" (BENCHMARKS.md, "The hand-over")."""
    log_decision_truth: bool = False
    """Not in the paper, a diagnostic: at every agent step where a takeover was allowed, the participant's ground
    truth of "needed" for the proposed action (``true_evaluation``) beside the decision taken, as the window
    figures ``window_decision_recall`` (share of the needed proposals taken over) and ``window_decision_precision``
    (share of the takeovers needed) of train_log.csv. Simulated participants only. Where the decision itself did
    not ask the judge (a learned gate), the judge's reference action is drawn for it, so the run is not draw for
    draw the one without this option. Why: the gates' precision and recall were read offline at checkpoints
    (experiments/gate_vs_judge.py); the hand-over and the blind-spot control need them over the run."""
    gate_temperature: float = 0.0
    """Not in the paper (its pi_g is deterministic, Eq. 1): with tau > 0 the gate takes over with probability
    sigmoid((Q_g(s,1) - Q_g(s,0) - threshold) / tau) instead of iff the difference is positive; 0 = Eq. 1.
    Such takeovers are the gate's decisions (the learner gets its -1 as after any), not exploration. Why:
    RLIF's learner is told "needed" with a probability that rises with the judge's own chance of calling its
    action needed (the 95/5 coin on a judge whose reference action is a sample), so the −1 it expects falls
    smoothly as its action improves; a deterministic gate thresholds that chance (a centred gate asks iff it
    is above 1/2), and an action a little better or worse below the threshold changes nothing the learner is
    told (BENCHMARKS.md, "A gate that asks with the judge's odds"). With the centred r_g the one-step
    difference is about 2p - 1 for a takeover judged needed with chance p; tau = 1/ln 19 = 0.34 makes a gate
    sure either way ask with 0.95 and 0.05, RLIF's coin. Measured after it was built: on Hopper the judge's
    chance is below 0.1 or above 0.9 at 93-95 % of decisions (BENCHMARKS.md, "Which needed actions it
    misses"), so the premise does not hold there; what the option still changes is that a gate near
    indifference asks about half the time instead of never."""
    # -- the gate's takeover budget
    takeover_budget: float = 0.0
    """Not in the paper: besides Eq. 1, Q_g(s,1) - Q_g(s,0) must be in the top ``takeover_budget`` fraction of
    the gate's last ``budget_window`` decisions; 0 = off (paper). Why: caps the attention rate directly."""
    budget_window: int = 1000
    """Not in the paper: decisions over which the takeover budget's quantile is taken."""
    # -- the learner's reward r_pi and its updates
    failure_as_takeover: bool = False
    """Not in the paper: r_pi = -1 on the learner's transition that ends in failure (``is_failure``: a safety
    cost, or terminated without arriving; a timeout is not a failure), as on one before a takeover; False =
    paper (0). Why: otherwise a crash is the learner's best outcome."""
    learner_continues_through_takeover: bool = False
    """Not in the paper's reading we keep as default: the learner's r_pi = -1 transition before a takeover leads
    to s_{t+k}, where control returns, and is bootstrapped there (done only if the episode terminated),
    instead of ending the learner's trajectory at s_t. Why: with the trajectory ended, every stretch that ends
    in a takeover is worth -gamma^k, between -0.99 and -0.82 for k = 1..20, so a learner that stands still and
    one that drives differ by little; continuing counts every takeover, so the rate of takeovers is what the
    learner minimises (paper §3.3: "agent control will resume at s_{t+T}")."""
    stagnation_as_failure: bool = False
    """Not in the paper: how standing still is resolved. When the learner has driven
    ``stagnation_window_steps`` agent-controlled steps in a row below ``stagnation_speed``, that step counts
    as a failure (``loop.is_failure``): r_pi = -1 with ``failure_as_takeover`` and a missed takeover for
    the gate with ``missed_takeover_penalty``; the count then starts again. Why: without it a learner that
    stands still gets r_pi = 0 for as long as the gate leaves it alone."""
    stagnation_window_steps: int = 30
    """Not in the paper: consecutive slow agent steps that make a stagnation failure (30 = 3 s at MetaDrive's
    0.1 s, the danger judge's ``stuck_window_s`` of expert-medium)."""
    stagnation_speed: float = 1.0
    """Not in the paper: m/s below which an agent step counts as slow (the danger judge's stuck speed)."""
    learner_bc_weight: float = 0.0
    """Not in the paper: weight of an extra actor step imitating the participant's actions in D_h (TD3
    learner, behaviour cloning beside the r_pi objective); 0 = off (paper: no learning from D_h). Why: the
    only option measured that moves the learner (BENCHMARKS.md, "Gate/learner options investigated")."""
    learner_n_step: int = 1
    """Not in the paper: the learner's critic target sums r_pi over up to n consecutive D_l transitions of one
    stretch of agent control before it bootstraps (n-step return, Rainbow/D4PG style, no off-policy
    correction); 1 = paper (one-step TD3). Why: a -1 falls on the one transition before a takeover, while
    the mistake that led there was made seconds earlier; with one-step targets it travels back one
    transition per sweep of the critic over it (BENCHMARKS.md, "the learner's sample efficiency")."""
    learner_updates_per_step: int = 1
    """Not in the paper: learner (actor-critic) gradient steps per trainer update, the gate and r_psi keep
    one; 1 = paper. Why: with a sparse, state-specific -1 the learner's critic, not the gate's, is what
    is short of updates (high update-to-data ratio, as REDQ/RLPD)."""
    fall_handling: Literal["terminal", "reference", "failure-as-takeover"] = "terminal"
    """Not in the paper: the learner's transition that ends an episode. ``terminal`` (default): stored with
    done = 1 and its r_pi (0 unless a takeover follows), so on MuJoCo a fall is a terminal r = 0, the best
    outcome when every reward is <= 0; ``reference``: the last transition of every episode is not stored
    (pd-perry/RLIF ``train_rlif_main.py`` inserts a transition one step later and never after the reset);
    ``failure-as-takeover``: a terminal failure gets r_pi = -1, done = 1 (as ``failure_as_takeover`` does
    for every failure)."""
    prior_expert_episodes: int = 0
    """Not in the paper: episodes of the participant's reference expert (its judge, ``prior_policy()``) put
    into D_l at r = 0 before the run, as RLIF's reference pre-fills its buffer with expert trajectories
    (``dataset_dir``, reward 0); 0 = none (paper: the learner is never trained on human samples)."""

    def __post_init__(self) -> None:
        if self.gate_oracle_until < 0:
            raise ConfigError(f"options.gate_oracle_until must be >= 0 (0 = off), got {self.gate_oracle_until}")
        if self.gate_oracle and self.gate_oracle_until:
            raise ConfigError("options.gate_oracle and options.gate_oracle_until exclude each other: gate_oracle "
                              "hands every decision to the participant, gate_oracle_until only those before a step")
        if self.gate_contrast_participant_action and not self.gate_sees_action:
            raise ConfigError("options.gate_contrast_participant_action needs options.gate_sees_action: a gate that "
                              "sees the state only cannot tell the participant's action from the learner's")


@dataclass(frozen=True)
class InterventionConfig:
    """How long a human-gated takeover lasts (PVP, RLIF, BC; AGSA's agent-gated segments are always T steps).

    The project's default, ``extend``, keeps the participant in control for at least ``min_steps`` (T) and
    then while they still want it. RLIF's reference (pd-perry/RLIF ``examples/train_rlif_main.py``:
    ``stop_intervene_time = t + intervene_n_steps``) is ``fixed``: exactly T steps, then one agent step,
    then the rule again. PVP's fake human has no minimum and may take over right after control returned
    (``min_steps = 1``, ``cooldown = False``)."""

    mode: Literal["extend", "fixed"] = "extend"
    """Not in the paper (its baselines' takeovers are the references'). ``extend``: at least ``min_steps``, then while the participant still wants control; ``fixed``: exactly
    T (``algorithm.takeover_steps``) steps."""
    min_steps: int = 0
    """Not in the paper. ``extend`` only: the minimum length of a human-gated takeover; 0 = T (``algorithm.takeover_steps``)."""
    cooldown: bool = True
    """No new takeover on the step right after one ends (the paper's ``previous_intervene``, Algorithm 1 line 4); False lets a
    human-gated participant take over again at once (PVP's fake human)."""


@dataclass(frozen=True)
class ScheduleConfig:
    """How a block paces training (agsa/block.py); the headless runner's evaluation, checkpoint and publish
    cadence is in RunConfig."""

    updates_per_step: float = 1.0
    """Gradient updates of each network per environment step; fractions carry over (Algorithm 1 line 12
    trains 'each step'; the number per step is not in the paper)."""


@dataclass(frozen=True)
class AGSAConfig:
    """Everything a condition's algorithm reads, in named groups (paper §3.5, Algorithm 1).

    The paper's parameters (Table 7): ``algorithm`` (T, lambda) and the three networks, ``learner``,
    ``gating`` and ``reward_model`` (each a NetworkConfig). The ablation switches of Table 2: ``ablations``.
    Options not in the paper, all off by default: ``options``. Scheduling: ``schedule``. The baselines'
    settings: ``baselines``. Override any field by its dotted key (``with_overrides``, ``--set``, a
    protocol's ``overrides``); the keys of the flat layout before these groups still work (LEGACY_KEYS).
    """

    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    """T and lambda (Table 7 'AGSA')."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """pi_l (§3.3; Table 7 'Common')."""
    gating: GateConfig = field(default_factory=GateConfig)
    """Q_g (§3.2; Table 7 'Common')."""
    reward_model: RewardModelConfig = field(default_factory=RewardModelConfig)
    """r_psi (§3.2, Eq. 2-3; Table 7 'Common' but for its batch and buffer)."""
    ablations: AblationConfig = field(default_factory=AblationConfig)
    """Table 2's switches."""
    options: OptionsConfig = field(default_factory=OptionsConfig)
    """Not in the paper; all off by default."""
    intervention: InterventionConfig = field(default_factory=InterventionConfig)
    """How long human-gated takeovers last (not in the paper; RLIF's and PVP's references differ)."""
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    """Updates per environment step (their number is not in the paper; Algorithm 1 line 12)."""
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    """The baseline conditions' settings (§4, Appendix C.2)."""


LEGACY_KEYS: dict[str, str] = {
    "takeover_steps": "algorithm.takeover_steps",
    "pref_reward_ratio": "algorithm.pref_reward_ratio",
    "use_eval_feedback": "ablations.use_eval_feedback",
    "use_pref_feedback": "ablations.use_pref_feedback",
    "rpsi_as_rpi": "ablations.rpsi_as_rpi",
    "failure_as_takeover": "options.failure_as_takeover",
    "learner_continues_through_takeover": "options.learner_continues_through_takeover",
    "learner_bc_weight": "options.learner_bc_weight",
    "ensemble_threshold": "baselines.ensemble_threshold",
    "updates_per_step": "schedule.updates_per_step",
    "gating.eval_centred": "options.eval_centred",
    "gating.unneeded_cost": "options.unneeded_cost",
    "gating.missed_takeover_penalty": "options.missed_takeover_penalty",
    "gating.epsilon_start": "options.epsilon_start",
    "gating.epsilon_end": "options.epsilon_end",
    "gating.epsilon_decay_steps": "options.epsilon_decay_steps",
    "gating.explored_takeover_penalises_learner": "options.explored_takeover_penalises_learner",
    "gating.q_init_bias": "options.q_init_bias",
    "gating.takeover_budget": "options.takeover_budget",
    "gating.budget_window": "options.budget_window",
    "gating.bootstrap_heads": "options.bootstrap_heads",
    "gating.bootstrap_prior_scale": "options.bootstrap_prior_scale",
    "gating.bootstrap_mask_p": "options.bootstrap_mask_p",
    "gating.bootstrap_switch_every": "options.bootstrap_switch_every",
    "stagnation_as_failure": "options.stagnation_as_failure",
    "stagnation_window_steps": "options.stagnation_window_steps",
    "stagnation_speed": "options.stagnation_speed",
}
"""AGSAConfig's dotted keys before its fields were grouped (old key -> new key). ``with_overrides`` accepts
them on an AGSAConfig, so protocols, ``--set`` commands in BENCHMARKS.md and stored run folders (grid.json)
written with them keep working; new protocols and docs use the new keys."""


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


def with_overrides(cfg: Any, overrides: dict[str, Any], path: str = "", *, where: str = "",
                   legacy: bool = False) -> Any:
    """Return a copy of a (nested) frozen dataclass with fields replaced from a dict.

    ``overrides`` is nested (``{"options": {"eval_centred": True}}``), dotted (``{"options.eval_centred":
    True}``) or both. Every value is checked against its field's type and range (``check_value``); unknown
    keys and bad values raise ConfigError naming the full dotted key (and ``where``, the layer it came
    from). On an AGSAConfig an old key of LEGACY_KEYS raises "renamed to X", unless ``legacy`` (stored run
    and grid files written before the rename: ``load_stored_overrides``).
    """
    if not path:
        overrides = _nest(flat_overrides(overrides, where=where, legacy=legacy, renames=isinstance(cfg, AGSAConfig)))
    known = {f.name: f for f in fields(cfg)}
    hints = _hints(type(cfg))
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        dotted = f"{path}{key}"
        if key not in known:
            raise ConfigError(f"{_at(where)}unknown setting '{dotted}'")
        current = getattr(cfg, key)
        if hasattr(current, "__dataclass_fields__"):
            if not isinstance(value, dict):
                raise ConfigError(f"{_at(where)}'{dotted}' is a group of settings, not a value (got {value!r})")
            changes[key] = with_overrides(current, value, dotted + ".", where=where)
        else:
            changes[key] = check_value(dotted, value, hints[key], where=where)
    return replace(cfg, **changes)


def flat_overrides(overrides: dict[str, Any], *, where: str = "", legacy: bool = False,
                   renames: bool = True) -> dict[str, Any]:
    """A nested or dotted override dict as ``{dotted key: value}``.

    An old key of LEGACY_KEYS is renamed to its new one when ``legacy`` is set (stored files), and refused
    in one line ("renamed to X") otherwise; ``renames`` = False (a dataclass other than AGSAConfig) skips
    the table. Setting one field twice (by its old and its new key) is an error.
    """
    flat: dict[str, Any] = {}
    given_as: dict[str, str] = {}
    for key, value in _flatten(overrides):
        new = LEGACY_KEYS.get(key, key) if renames else key
        if new != key and not legacy:
            raise ConfigError(f"{_at(where)}'{key}' was renamed to '{new}'; use '{new}'")
        if new in flat:
            old, current = sorted((key, given_as[new]), key=lambda k: k == new)
            raise ConfigError(f"{_at(where)}'{old}' is the old name of '{current}'; set it once, as '{current}'")
        flat[new], given_as[new] = value, key
    return flat


def renamed_legacy_keys(overrides: dict[str, Any]) -> dict[str, Any]:
    """A nested AGSAConfig override dict with every old key of LEGACY_KEYS moved to its new place.

    ``{"failure_as_takeover": True, "gating": {"eval_centred": True, "lr": 1e-3}}`` ->
    ``{"options": {"failure_as_takeover": True, "eval_centred": True}, "gating": {"lr": 1e-3}}``.
    Setting a field by its old and its new key at once is an error.
    """
    return _nest(flat_overrides(overrides, legacy=True))


STORED_OVERRIDES_VERSION = 2
"""Version of the dotted keys in stored run and grid files: 1 = the flat layout before the groups
(LEGACY_KEYS), 2 = the grouped keys."""


def load_stored_overrides(overrides: dict[str, Any], version: int | None) -> dict[str, Any]:
    """Overrides read back from a stored file (grid.json, run.json) in today's grouped keys.

    Files without a version were written before it was recorded and may use the old keys; they are
    renamed. A file of a newer version than this code knows is refused."""
    if version is not None and version > STORED_OVERRIDES_VERSION:
        raise ConfigError(f"stored settings of version {version}; this version of AGSA Study reads up to "
                          f"{STORED_OVERRIDES_VERSION}")
    legacy = version is None or version < STORED_OVERRIDES_VERSION
    return _nest(flat_overrides(overrides, legacy=legacy))


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    nested: dict[str, Any] = {}
    for key, value in flat.items():
        node = nested
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"'{key}': '{part}' is set to a value and has settings below it")
        if isinstance(node.get(leaf), dict):
            raise ConfigError(f"'{key}' is set to a value and has settings below it")
        node[leaf] = value
    return nested


def _at(where: str) -> str:
    return f"{where}: " if where else ""


RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    # leaf field name: (low, high, low exclusive); high is inclusive
    "lr": (0.0, None, True),
    "weight_decay": (0.0, None, False),
    "batch_size": (1, None, False),
    "buffer_size": (1, None, False),
    "gamma": (0.0, 1.0, False),
    "tau": (0.0, 1.0, True),
    "learning_starts": (0, None, False),
    "policy_delay": (1, None, False),
    "target_noise": (0.0, None, False),
    "noise_clip": (0.0, None, False),
    "exploration_noise": (0.0, None, False),
    "sac_alpha": (0.0, None, False),
    "output_bound": (0.0, None, True),
    "takeover_steps": (1, None, False),
    "pref_reward_ratio": (0.0, None, False),
    "unneeded_cost": (0.0, None, False),
    "missed_takeover_penalty": (0.0, None, False),
    "epsilon_start": (0.0, 1.0, False),
    "epsilon_end": (0.0, 1.0, False),
    "epsilon_decay_steps": (1, None, False),
    "bootstrap_heads": (0, None, False),
    "bootstrap_prior_scale": (0.0, None, False),
    "bootstrap_mask_p": (0.0, 1.0, True),
    "bootstrap_switch_every": (1, None, False),
    "gate_temperature": (0.0, None, False),
    "takeover_budget": (0.0, 1.0, False),
    "budget_window": (1, None, False),
    "stagnation_window_steps": (1, None, False),
    "stagnation_speed": (0.0, None, False),
    "learner_bc_weight": (0.0, None, False),
    "learner_n_step": (1, None, False),
    "learner_updates_per_step": (1, None, False),
    "updates_per_step": (0.0, None, False),
    "ensemble_threshold": (0.0, None, False),
    "ensemble_size": (1, None, False),
    "ensemble_warmup_samples": (0, None, False),
    "fp_threshold": (0.0, 1.0, False),
    "fp_recon_weight": (0.0, None, False),
    "fp_latent_dim": (1, None, False),
    "dagger_switch_prob": (0.0, 1.0, False),
    "pvp_q_bound": (0.0, None, True),
    "min_steps": (0, None, False),
    "prior_expert_episodes": (0, None, False),
}
"""Allowed ranges of numeric settings by field name (any group); a value outside is refused where it enters
(``--set``, a protocol's overrides), not deep in torch."""


def check_value(key: str, value: Any, annotation: Any, *, where: str = "") -> Any:
    """``value`` as a value of a field typed ``annotation`` (int for a float widened, a list for a tuple
    converted), or ConfigError in one line: ``--set options.eval_centred=maybe`` is refused, not stored as
    the string "maybe"."""
    import typing

    from pydantic import ValidationError

    if isinstance(value, list):
        value = tuple(value)
    try:
        checked = _adapter(annotation).validate_python(value, strict=True)
    except ValidationError as exc:
        choices = typing.get_args(annotation) if typing.get_origin(annotation) is typing.Literal else ()
        wanted = (f"one of {', '.join(map(repr, choices))}" if choices
                  else getattr(annotation, "__name__", None) or str(annotation).replace("typing.", ""))
        msg = exc.errors()[0].get("msg", "invalid value")
        raise ConfigError(f"{_at(where)}'{key}' must be {wanted}, got {value!r} ({msg})") from None
    low, high, low_exclusive = RANGES.get(key.rsplit(".", 1)[-1], (None, None, False))
    if isinstance(checked, int | float) and not isinstance(checked, bool):
        if low is not None and (checked < low or (low_exclusive and checked == low)):
            raise ConfigError(f"{_at(where)}'{key}' must be {'>' if low_exclusive else '>='} {low}, got {checked!r}")
        if high is not None and checked > high:
            raise ConfigError(f"{_at(where)}'{key}' must be <= {high}, got {checked!r}")
    return checked


_ADAPTERS: dict[Any, Any] = {}


def _adapter(annotation: Any) -> Any:
    from pydantic import TypeAdapter

    key = repr(annotation)
    if key not in _ADAPTERS:
        _ADAPTERS[key] = TypeAdapter(annotation)
    return _ADAPTERS[key]


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    import typing

    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _flatten(overrides: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every leaf of a nested override dict (a dict value is a group of settings)."""
    out: list[tuple[str, Any]] = []
    for key, value in overrides.items():
        if isinstance(value, dict) and value:
            out.extend(_flatten(value, f"{prefix}{key}."))
        else:
            out.append((f"{prefix}{key}", value))
    return out
