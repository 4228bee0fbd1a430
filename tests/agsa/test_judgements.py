"""Judgements as classes (agsa/participants/judgement.py): the registry's refusals and PVP's reference fake
human on the real MetaDrive simulator."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agsa.config import ConfigError, EnvConfig
from agsa.participants import DriveContext, make_participant
from agsa.participants.expert import expert_distribution
from agsa.participants.judgement import PVPReferenceJudgement, make_judgement
from agsa.participants.simulated import load_profiles


@pytest.mark.parametrize(("settings", "simulator", "message"), [
    ({"name": "nope"}, "metadrive", "unknown judgement 'nope' for metadrive; known: danger, egpo, pvp-reference"),
    ({"name": "value"}, "metadrive", "unknown judgement 'value' for metadrive"),
    ({"name": "danger"}, "mujoco", "unknown judgement 'danger' for mujoco"),
    ({"name": "danger", "free_level": 0.9}, "metadrive", "judgement 'danger' has no settings ['free_level']"),
    ({"name": "pvp-reference", "free_level": 2}, "metadrive", "free_level must be in [0, 1]"),
    ({"name": "danger", "lookahead_s": 0}, "metadrive", "lookahead_s, stuck_window_s and stuck_speed_ms must be > 0"),
])
def test_a_bad_judgement_table_is_refused_in_one_line(settings, simulator, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        make_judgement(settings, None, simulator)


def test_only_the_settings_of_the_chosen_judgement_are_in_a_profile():
    for profile in load_profiles().values():
        assert "takeover_threshold" not in vars(profile) and "lookahead_s" not in vars(profile)
    assert load_profiles()["pvp-fakehuman"].judgement == {"name": "pvp-reference", "free_level": 0.95}
    assert load_profiles()["pvp-fakehuman"].expert_std == (0.1365, 0.4583)
    assert load_profiles()["pvp-fakehuman-own-std"].expert_std is None


def test_expert_std_can_be_changed_after_a_comma():
    from agsa.participants.simulated import _profile_with

    base = load_profiles()["pvp-fakehuman"]
    assert _profile_with(base, ["expert_std=0.2/0.5"]).expert_std == (0.2, 0.5)
    assert _profile_with(base, ["expert_std=none"]).expert_std is None
    with pytest.raises(ConfigError, match="expert_std must be two stds > 0"):
        _profile_with(base, ["expert_std=0.2"])
    with pytest.raises(ConfigError, match="participant setting 'expert_std=a/b'"):
        _profile_with(base, ["expert_std=a/b"])


def test_a_bad_expert_std_is_refused_when_the_profile_is_made():
    base = load_profiles()["pvp-fakehuman"]
    for bad in [(0.1,), (0.1, 0.0), (0.1, 0.2, 0.3)]:
        with pytest.raises(ConfigError, match="expert_std must be two stds > 0"):
            replace(base, expert_std=bad)


@pytest.fixture(scope="module")
def env():
    from agsa.sim.env import DrivingEnv

    e = DrivingEnv(EnvConfig(), split="train", seed=0)
    e.reset(100)
    for _ in range(15):
        e.step(np.array([0.0, 0.5]))
    yield e
    e.close()


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["pvp-fakehuman", "pvp-fakehuman-own-std"])
def test_pvp_reference_is_the_experts_density_below_1_minus_the_free_level(env, profile):
    p = make_participant(profile, seed=0)
    assert isinstance(p.judgement, PVPReferenceJudgement)
    mean, std = expert_distribution(env.vehicle)
    if p.profile.expert_std is not None:  # pvp-fakehuman: the reference expert's, whatever MetaDrive's says here
        std = np.asarray(p.profile.expert_std)
    by_hand = lambda a: math.prod(  # noqa: E731
        math.exp(-0.5 * ((a[i] - mean[i]) / std[i]) ** 2) / (std[i] * math.sqrt(2 * math.pi)) for i in range(2))
    for a in (mean, mean + 3 * std, np.array([-1.0, -1.0])):
        c = DriveContext(env, env.obs, np.asarray(a, np.float32), env_step=0)
        assert p.judgement.density(c) == pytest.approx(by_hand(np.asarray(a, np.float32)), rel=1e-5)
        assert p.true_evaluation(c).needed == (by_hand(np.asarray(a, np.float32)) < 0.05)
    assert not p.true_evaluation(DriveContext(env, env.obs, mean.astype(np.float32), env_step=0)).needed
    assert p.wants_takeover(DriveContext(env, env.obs, np.array([-1.0, -1.0], np.float32), env_step=0))


@pytest.mark.slow
def test_pvp_fakehuman_acts_by_samples_of_the_experts_gaussian_with_no_delay(env):
    p = make_participant("pvp-fakehuman", seed=0)
    mean, _ = expert_distribution(env.vehicle)
    std = np.asarray(p.profile.expert_std)
    far = np.array([-1.0, -1.0], np.float32)
    acts = np.stack([p.act(DriveContext(env, env.obs, far, env_step=10 * i)) for i in range(200)])
    # No reaction delay: the first step of a takeover is already the expert's, not the learner's action.
    assert np.abs(acts - far).min(axis=1).min() > 0.1
    # Steering (mean well inside [-1, 1]) is the expert's Gaussian; throttle is clipped at 1 (its mean is near
    # it), so only its spread is checked.
    z = (acts[:, 0] - mean[0]) / std[0]
    assert z.std() == pytest.approx(1.0, abs=0.15) and abs(z.mean()) < 0.3
    assert acts[:, 1].std() > 0


@pytest.mark.slow
@pytest.mark.parametrize("saved_as", ["state_dict", "pickled"])
def test_a_resumed_fakehuman_judges_with_its_own_gaussian_and_continues_its_streams(env, saved_as):
    """A checkpoint once pickled the participant's ``__dict__``: the judgement's bound ``expert_gaussian``
    came back onto an empty copy of the participant, so a resumed pvp-fakehuman run died at its first
    judgement ('SimulatedParticipant' object has no attribute 'profile'). ``pickled`` is such an old
    checkpoint: only its streams are taken."""
    import pickle

    from agsa.loop import _load_participant_state, _participant_state

    p = make_participant("pvp-fakehuman", seed=3)
    mean, _ = expert_distribution(env.vehicle)
    ctxs = [DriveContext(env, env.obs, np.clip(mean + d, -1, 1).astype(np.float32), env_step=0)
            for d in np.linspace(-0.6, 0.6, 40)[:, None] * np.array([1.0, 0.2])]
    for c in ctxs[:10]:  # move every stream on a little before the checkpoint
        p.evaluate(c), p.act(c), p.prefer(_seg(1.0), _seg(0.0))
    state = (_participant_state(p, interactive=False) if saved_as == "state_dict"
             else {"pickled": pickle.dumps(p.__dict__)})
    q = make_participant("pvp-fakehuman", seed=3)
    _load_participant_state(q, state)
    p.begin_episode()  # checkpoints are taken between episodes
    assert [q.judgement.density(c) for c in ctxs] == [p.judgement.density(c) for c in ctxs]
    assert [q.evaluate(c) for c in ctxs] == [p.evaluate(c) for c in ctxs]
    assert np.array_equal(np.stack([q.act(c) for c in ctxs]), np.stack([p.act(c) for c in ctxs]))
    fresh = make_participant("pvp-fakehuman", seed=3)  # the streams did move: a fresh one acts otherwise
    assert not np.array_equal(np.stack([fresh.act(c) for c in ctxs]), np.stack([q.act(c) for c in ctxs]))


def _seg(ret: float):
    from agsa.participants import Segment

    s = Segment()
    s.append(np.zeros(3), np.zeros(2), ret, 0.0)
    return s


@pytest.mark.slow
def test_the_reference_std_lets_a_near_expert_learner_drive_and_the_own_std_does_not(env):
    """The point of ``expert_std`` (BENCHMARKS.md, "PVP's fake human"): with the reference expert's std a
    learner at the expert's mean + N(0, 0.1) is rarely taken over; with MetaDrive's expert's own std (steering
    ~0.006) most of its actions are. States from the expert driving two training maps."""
    ref, own = make_participant("pvp-fakehuman", seed=0), make_participant("pvp-fakehuman-own-std", seed=0)
    rng = np.random.default_rng(0)
    needed = {"ref": [], "own": []}
    for map_seed in (100, 101):
        env.reset(map_seed)
        for t in range(120):
            mean, _ = expert_distribution(env.vehicle)
            a = np.clip(mean + rng.normal(0.0, 0.1, 2), -1, 1).astype(np.float32)
            c = DriveContext(env, env.obs, a, env_step=t)
            needed["ref"].append(ref.true_evaluation(c).needed)
            needed["own"].append(own.true_evaluation(c).needed)
            if env.step(np.clip(mean, -1, 1).astype(np.float32)).done:
                break
    assert len(needed["ref"]) > 100
    assert np.mean(needed["ref"]) < 0.1 < 0.4 < np.mean(needed["own"])
