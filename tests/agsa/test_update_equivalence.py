"""The faster updates of issue 23 are the same learning maths: from the same seed and minibatches, the first
updates of TD3 and SAC give the weights the pre-issue-23 implementation gives (tests/agsa/
reference_learners.py: separate critic MLPs, per-parameter AdamW, critic weight gradients in the actor step),
to float tolerance; the optimiser and the Polyak update on their own as well."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agsa.config import LearnerConfig
from agsa.learners import build_learner
from agsa.nets import adamw, mlp, soft_update
from tests.agsa.reference_learners import ReferenceSAC, ReferenceTD3, adamw_loop, soft_update_loop

UPDATES = 1000


@pytest.fixture
def float64():
    """The two implementations in double precision: what is compared is their maths, and in float32 the rounding
    differences of batched against separate matmuls, amplified over hundreds of updates, depend on the CPU's
    kernels (on an AMD EPYC they exceed 1e-3 after 1,000 SAC updates, where the machines the test was written on
    kept them below 1e-4)."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def _batches(obs_dim: int, act_dim: int, n: int, b: int):
    """Fixed minibatches of a bootstrapped problem: r = -(a - 0.5 tanh s_0)^2, s' = s + noise, done 1 in 10."""
    rng = np.random.default_rng(0)
    for _ in range(n):
        s = rng.normal(size=(b, obs_dim)).astype(np.float32)
        a = rng.uniform(-1, 1, (b, act_dim)).astype(np.float32)
        r = -((a[:, 0] - 0.5 * np.tanh(s[:, 0])) ** 2).astype(np.float32)
        s2 = (s + 0.1 * rng.normal(size=s.shape)).astype(np.float32)
        d = (rng.random(b) < 0.1).astype(np.float32)
        yield tuple(torch.as_tensor(x) for x in (s, a, r, s2, d))


def _max_rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp(min=1e-6))


@pytest.mark.parametrize("layer_norm", [False, True], ids=["plain", "layernorm"])
@pytest.mark.parametrize(("algo", "updates"), [("td3", 300), ("sac", UPDATES)])
def test_the_first_updates_match_the_previous_implementation(algo, updates, layer_norm, float64):
    """SAC: 1,000 updates. TD3: 300, because TD3 on this problem amplifies any perturbation of rounding size
    (1e-7) to 1e-3 .. 1e-1 within 1,000 updates (the next test shows it on the reference alone), and the
    batched matmuls and the fused AdamW round differently from the separate MLPs and the loop; they agree to
    float rounding for as long as that perturbation stays small (the optimiser on its own: the last test). Both run
    in float64 (the fixture), where that rounding is 1e-16 and they agree to 1e-8."""
    cfg = LearnerConfig(algo=algo, hidden=(64, 64), batch_size=64, critic_layer_norm=layer_norm)
    torch.manual_seed(0)
    new = build_learner(5, 2, cfg, torch.Generator().manual_seed(1))
    torch.manual_seed(0)
    old = (ReferenceTD3 if algo == "td3" else ReferenceSAC)(5, 2, cfg, torch.Generator().manual_seed(1))
    for batch in _batches(5, 2, updates, 64):
        batch = tuple(x.double() for x in batch)
        new.update(*batch)
        old.update(*batch)
    assert torch.equal(new.generator.get_state(), old.generator.get_state())  # the same random draws
    for k, v in old.actor.state_dict().items():
        assert _max_rel(new.actor.state_dict()[k], v) < 1e-8, k
    for net_new, net_old in ((new.qf, old.qf), (new.qf_target, old.qf_target)):
        for k, v in net_old.state_dict().items():
            assert _max_rel(net_new.twin_state_dict()[k], v) < 1e-8, k
    if algo == "sac":
        assert new.alpha == pytest.approx(old.alpha, rel=1e-8)
    moved = [float((v - p).abs().max()) for v, p in zip(old.actor.state_dict().values(),
                                                            _fresh_actor(algo, cfg).state_dict().values())]
    assert max(moved) > 0.02  # the runs trained: agreement is not that of two untouched networks


def test_td3_here_amplifies_a_rounding_sized_perturbation():
    cfg = LearnerConfig(algo="td3", hidden=(64, 64), batch_size=64)
    runs = []
    for perturb in (0.0, 1e-7):
        torch.manual_seed(0)
        ref = ReferenceTD3(5, 2, cfg, torch.Generator().manual_seed(1))
        with torch.no_grad():
            for p in ref.actor.parameters():
                p.mul_(1.0 + perturb)
        runs.append(ref)
    for i, batch in enumerate(_batches(5, 2, UPDATES, 64)):
        for ref in runs:
            ref.update(*batch)
        if i == 0:
            first = max(_max_rel(a.detach(), b.detach()) for a, b in zip(runs[0].actor.parameters(), runs[1].actor.parameters()))
    last = max(_max_rel(a.detach(), b.detach()) for a, b in zip(runs[0].actor.parameters(), runs[1].actor.parameters()))
    assert first < 1e-6 and last > 1e-3, (first, last)


def _fresh_actor(algo: str, cfg: LearnerConfig):
    torch.manual_seed(0)
    return (ReferenceTD3 if algo == "td3" else ReferenceSAC)(5, 2, cfg, torch.Generator().manual_seed(1)).actor


def test_fused_adamw_and_the_multi_tensor_polyak_update_are_the_loops_they_replace():
    """Along 1,000 steps of a training run, each fused AdamW step from the loop's own parameters, moments
    and gradients lands where the loop's step lands, to float rounding (over a whole run the two drift
    apart as rounding differences do: Adam divides by sqrt(v), which grows them where gradients are
    small). The multi-tensor Polyak update is the loop's, bit for bit."""
    torch.manual_seed(0)
    nets = [mlp(7, 3, (32, 32)) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    targets = [mlp(7, 3, (32, 32)) for _ in range(2)]
    targets[1].load_state_dict(targets[0].state_dict())
    fused, loop = adamw(nets[0], 1e-3, 1e-3), adamw_loop(nets[1], 1e-3, 1e-3)
    x, y = torch.randn(256, 7), torch.randn(256, 3)
    worst = 0.0
    for _ in range(UPDATES):
        with torch.no_grad():  # the fused optimiser starts each step from the loop's state
            for a, b in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
                a.copy_(b)
                if b in loop.state:
                    fused.state[a] = {k: v.clone() for k, v in loop.state[b].items()}
        for net, opt in ((nets[0], fused), (nets[1], loop)):
            loss = ((net(x) - y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        worst = max(worst, *(_max_rel(a.detach(), b.detach()) for a, b in zip(nets[0].parameters(), nets[1].parameters())))
        soft_update(targets[0], nets[1], 0.005)
        soft_update_loop(targets[1], nets[1], 0.005)
    assert worst < 1e-6
    for a, b in zip(targets[0].parameters(), targets[1].parameters(), strict=True):
        assert torch.equal(a, b)
    assert fused.param_groups[0]["fused"]
    fused.load_state_dict(loop.state_dict())  # an unfused optimiser's state (a checkpoint from before)
    assert fused.param_groups[0]["fused"]  # keeps the fast kernel


def test_the_one_pass_bradley_terry_loss_is_the_two_pass_one():
    from agsa.buffers import PreferenceBatch
    from agsa.nets import RewardNet
    from agsa.reward_model import bradley_terry_loss, segment_return

    torch.manual_seed(0)
    net = RewardNet(6, 2, (32, 32), 1.0)
    rng = np.random.default_rng(0)
    f = np.float32
    mask = (rng.random((64, 4)) < 0.8).astype(f)
    batch = PreferenceBatch(rng.normal(size=(64, 4, 6)).astype(f), rng.uniform(-1, 1, (64, 4, 2)).astype(f), mask,
                            rng.normal(size=(64, 4, 6)).astype(f), rng.uniform(-1, 1, (64, 4, 2)).astype(f), mask[::-1].copy(),
                            rng.choice([0.0, 0.5, 1.0], 64).astype(f))
    loss, logits = bradley_terry_loss(net, batch)
    t = torch.as_tensor
    two_pass = (segment_return(net, t(batch.seg_obs), t(batch.seg_actions), t(batch.seg_mask))
                - segment_return(net, t(batch.prev_obs), t(batch.prev_actions), t(batch.prev_mask)))
    torch.testing.assert_close(logits, two_pass, rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(loss, torch.nn.functional.binary_cross_entropy_with_logits(two_pass, t(batch.prefs)))
