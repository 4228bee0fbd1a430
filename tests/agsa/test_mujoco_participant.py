"""The MuJoCo proxy human (agsa/participants/mujoco.py) and the shipped Hopper experts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agsa.config import ConfigError, EnvConfig, MapBlock
from agsa.evaluation import evaluate_participant
from agsa.participants.base import DriveContext, Segment
from agsa.participants.mujoco import EXPERTS_DIR, MujocoParticipant, load_expert, load_mujoco_profiles
from agsa.participants.simulated import check_participant, make_participant
from agsa.sim.mujoco_env import MujocoEnv

pytest.importorskip("mujoco")

HOPPER = EnvConfig(kind="mujoco", gym_id="Hopper-v5", train_maps=MapBlock(0, 1000), test_maps=MapBlock(5000, 3))
BANDS = {
    # Hopper (issue 16): about 20 %, 50 % and 100 % (paper §4.1).
    "hopper": {"low": (10.0, 35.0), "medium": (35.0, 70.0), "high": (85.0, 130.0)},
    # Walker2d (issue 27): 20 %, 70 % and 110 %, the levels of RLIF's released Walker2d plots, +-10 points
    # (experiments/train_mujoco_expert.py picks a level inside that band).
    "walker2d": {"low": (10.0, 30.0), "medium": (60.0, 80.0), "high": (100.0, 120.0),
                 # The reference protocol's fixed judge: the best snapshot reached (86.7 % on walker2d.toml's test
                 # seeds), shipped while the high level is not reached; it must beat the medium expert's band.
                 "judge": (80.0, 100.0)},
    # HalfCheetah (issue 27): about 40 %, 60 % and 100 % (Appendix C.1), +-10 points.
    "halfcheetah": {"low": (30.0, 50.0), "medium": (50.0, 70.0), "high": (90.0, 110.0)},
}
"""D4RL-normalised score bands of the levels, by task family."""
GYM_IDS = {"hopper": "Hopper-v5", "walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5"}
SHIPPED_ALL = sorted(tuple(p.stem.split("-", 1)) for fam in BANDS for p in EXPERTS_DIR.glob(f"{fam}-*.pt"))
"""(family, level) of every shipped expert file."""
SHIPPED = sorted(level for fam, level in SHIPPED_ALL if fam == "hopper")


@pytest.fixture(scope="module")
def medium() -> MujocoParticipant:
    return make_participant("hopper-medium", seed=0)


def expert_states(p: MujocoParticipant, n: int, seed: int = 3) -> list[np.ndarray]:
    """States the expert itself visits on one seeded episode (every 5th step)."""
    env = MujocoEnv(HOPPER, seed=0)
    obs, states = env.reset(seed), []
    for t in range(5 * n):
        if t % 5 == 0:
            states.append(obs)
        res = env.step(p.expert.action(obs))
        obs = res.obs
        if res.done:
            break
    env.close()
    return states


def ctx(obs: np.ndarray, action: np.ndarray) -> DriveContext:
    return DriveContext(env=None, obs=obs, agent_action=np.asarray(action, np.float32), env_step=0)  # type: ignore[arg-type]


def test_profiles_name_shipped_experts_and_are_known_participants():
    profiles = load_mujoco_profiles()
    assert {"hopper-low", "hopper-medium"} <= set(profiles)
    for level in SHIPPED:
        check_participant(f"hopper-{level}")
        assert profiles[f"hopper-{level}"].expert_path.is_file()
    assert {"low", "medium"} <= set(SHIPPED)


def test_value_judge_on_hand_checked_actions(medium):
    s = expert_states(medium, 1)[0]  # the initial state of reset seed 3
    a_h = medium.expert.action(s)
    # The expert's own action: Q(s, a_h) > Q(s, a_h) is false, so not needed (Appendix C.1's strict comparison).
    assert medium.value_gap(s, a_h) == 0.0
    assert not medium.takeover_needed(ctx(s, a_h))
    assert medium.evaluate(ctx(s, a_h)) == 0 and not medium.wants_takeover(ctx(s, a_h))
    # The negated action (every joint torque reversed) is clearly worse under the expert's critic.
    assert medium.value_gap(s, -a_h) > 0.0
    assert medium.takeover_needed(ctx(s, -a_h)) and medium.evaluate(ctx(s, -a_h)) == 1
    assert medium.true_evaluation(ctx(s, -a_h)).needed


def test_value_judge_calls_bad_actions_needed_along_the_experts_own_trajectory(medium):
    states = expert_states(medium, 40)
    rng = np.random.default_rng(0)
    negated = [medium.takeover_needed(ctx(s, -medium.expert.action(s))) for s in states]
    extreme = [medium.takeover_needed(ctx(s, rng.choice([-1.0, 1.0], size=3))) for s in states]
    own = [medium.takeover_needed(ctx(s, medium.expert.action(s))) for s in states]
    assert len(states) >= 20 and not any(own)
    # The expert's critic is an imperfect judge (C.2: "value-gated intervention can be inaccurate"): measured
    # on these 40 states, it prefers its own action to the negated one at 80 %, to a random corner at 82.5 %.
    assert np.mean(negated) >= 0.7 and np.mean(extreme) >= 0.7


def test_lapses_and_accuracy_knobs_change_the_answers(medium):
    s = expert_states(medium, 1)[0]
    bad = ctx(s, -medium.expert.action(s))
    lapsing = MujocoParticipant(replace(medium.profile, monitoring_lapse=1.0), seed=0, expert=medium.expert)
    assert not lapsing.wants_takeover(bad)
    # As for the driving profiles, accuracy is clipped to [0.5, 1]: a participant is never worse than chance.
    wrong = MujocoParticipant(replace(medium.profile, eval_accuracy=0.0), seed=0, expert=medium.expert)
    answers = [wrong.evaluate(bad) for _ in range(200)]
    assert 0.35 < np.mean(answers) < 0.65
    assert all(medium.evaluate(bad) == 1 for _ in range(20))  # the shipped profile: accuracy 1


def test_a_mujoco_profile_setting_can_be_changed_for_one_run(medium):
    """'NAME,FIELD=VALUE' as for the driving profiles: a profile field or a setting of its judgement, checked as a
    loaded profile is (e.g. RLIF with a participant that misses half the takeovers its judge calls for)."""
    from agsa.config import ConfigError

    p = make_participant("hopper-medium-rlif,monitoring_lapse=0.5,intervene_prob=0.8", seed=0)
    shipped = make_participant("hopper-medium-rlif", seed=0)
    assert (p.profile.monitoring_lapse, shipped.profile.monitoring_lapse) == (0.5, 0.0)
    assert (p.judgement.intervene_prob, shipped.judgement.intervene_prob) == (0.8, 0.95)
    assert p.profile.judgement["judge"] == shipped.profile.judgement["judge"] == "hopper-high.pt"
    assert make_participant("hopper-medium-rlif,judge=hopper-medium.pt").profile.judgement["judge"] == "hopper-medium.pt"
    # The lapse does what it says: of the takeovers the judge calls for, about half happen.
    s = expert_states(medium, 1)[0]
    bad = ctx(s, -medium.expert.action(s))
    asked = [p.wants_takeover(bad) for _ in range(2000)]
    assert shipped.judgement.judge(bad).needed
    assert abs(np.mean(asked) - 0.5 * 0.8) < 0.04
    for bad_spec in ("hopper-medium-rlif,monitoring_lapse=2", "hopper-medium-rlif,nope=1", "hopper-medium,act=fly",
                     "hopper-medium-rlif,intervene_prob=often", "hopper-medium-rlif,judge=missing.pt"):
        with pytest.raises(ConfigError):
            check_participant(bad_spec)


def test_preference_compares_segment_rewards(medium):
    def seg(rewards: list[float]) -> Segment:
        s = Segment()
        for r in rewards:
            s.append(np.zeros(11), np.zeros(3), r, 0.0)
        return s

    assert medium.prefer(seg([3.0, 3.0]), seg([1.0, 1.0])) == 1.0
    assert medium.prefer(seg([1.0, 1.0]), seg([3.0, 3.0])) == 0.0
    assert medium.prefer(seg([2.0, 2.0]), seg([2.0, 2.0])) == 0.5


def test_every_shipped_expert_has_a_profile_of_its_name():
    profiles = load_mujoco_profiles()
    for fam, level in SHIPPED_ALL:
        check_participant(f"{fam}-{level}")
        assert profiles[f"{fam}-{level}"].expert_path == EXPERTS_DIR / f"{fam}-{level}.pt"
    assert ("walker2d", "low") in SHIPPED_ALL


@pytest.mark.parametrize(("family", "level"), SHIPPED_ALL)
def test_shipped_expert_scores_in_its_band(family, level):
    expert = load_expert(EXPERTS_DIR / f"{family}-{level}.pt")
    assert expert.env_id == GYM_IDS[family] and "command" in expert.meta
    env = MujocoEnv(replace(HOPPER, gym_id=GYM_IDS[family]), seed=0)
    p = make_participant(f"{family}-{level}", seed=0)
    summary = evaluate_participant(env, p, 3)
    env.close()
    lo, hi = BANDS[family][level]
    assert lo <= env.normalized_score(summary.episodic_return) <= hi


def _marked_side(p):
    """A real Hopper start state, the judge's mean action there and the unit direction v that marks the side."""
    env = MujocoEnv(HOPPER, seed=0)
    obs = env.reset(0)
    env.close()
    a_j = p.judgement.judge_expert.action(obs)
    v = np.random.default_rng(0).normal(size=a_j.shape[0])  # BLIND_SPOT_SEED
    return env, obs, a_j, v / np.linalg.norm(v)


def test_a_blind_spot_participant_never_takes_over_when_the_learner_errs_to_one_side():
    p = make_participant("hopper-medium-rlif,lapse_pattern=blind-spot", seed=0)
    plain = make_participant("hopper-medium-rlif", seed=0)
    env, obs, a_j, v = _marked_side(p)
    for step, delta in enumerate((0.3, 0.6, 0.9)):
        worse = np.clip(a_j + delta * v, -1, 1).astype(np.float32)  # errs to the blind side
        assert p.in_blind_spot(obs, worse) and not p.in_blind_spot(obs, np.clip(a_j - delta * v, -1, 1))
        ctx = DriveContext(env=env, obs=obs, agent_action=worse, env_step=step)
        assert not any(p.wants_takeover(replace(ctx, env_step=100 * step + k)) for k in range(20))
    # Outside the blind spot it decides as the plain profile does (the same streams); the verdict is not touched.
    other = np.clip(a_j - 0.9 * v, -1, 1).astype(np.float32)
    ctxs = [DriveContext(env=env, obs=obs, agent_action=other, env_step=k) for k in range(40)]
    assert [p.wants_takeover(c) for c in ctxs] == [plain.wants_takeover(c) for c in ctxs]
    assert p.judgement.judge(ctxs[0]).needed == plain.judgement.judge(ctxs[0]).needed
    with pytest.raises(ConfigError, match="lapse_pattern"):
        make_participant("hopper-medium-rlif,lapse_pattern=sometimes", seed=0)


def test_a_one_sided_participant_takes_over_on_that_side_needed_or_not():
    p = make_participant("hopper-medium-rlif,false_alarm_pattern=one-side", seed=0)
    plain = make_participant("hopper-medium-rlif", seed=0)
    env, obs, a_j, v = _marked_side(p)
    near = np.clip(a_j + 0.01 * v, -1, 1).astype(np.float32)  # a hair off the judge's action, on the marked side
    ctxs = [DriveContext(env=env, obs=obs, agent_action=near, env_step=k) for k in range(200)]
    assert p.in_blind_spot(obs, near) and not plain.judgement.judge(ctxs[0]).needed  # on the side, not needed
    ours, theirs = sum(map(p.wants_takeover, ctxs)), sum(map(plain.wants_takeover, ctxs))
    assert ours >= 170 and theirs <= 30  # the needed action's 0.95 there; the plain coin's 0.05
    # Off the marked side it decides as the plain profile does (the same streams).
    other = np.clip(a_j - 0.9 * v, -1, 1).astype(np.float32)
    p2, plain2 = (make_participant(n, seed=1) for n in ("hopper-medium-rlif,false_alarm_pattern=one-side",
                                                         "hopper-medium-rlif"))
    ctxs = [DriveContext(env=env, obs=obs, agent_action=other, env_step=k) for k in range(40)]
    assert [p2.wants_takeover(c) for c in ctxs] == [plain2.wants_takeover(c) for c in ctxs]
    with pytest.raises(ConfigError, match="false_alarm_pattern"):
        make_participant("hopper-medium-rlif,false_alarm_pattern=both", seed=0)
    with pytest.raises(ConfigError, match="same side"):
        make_participant("hopper-medium-rlif,false_alarm_pattern=one-side,lapse_pattern=blind-spot", seed=0)
