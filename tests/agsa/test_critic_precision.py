"""learner.critic_precision = "bfloat16": the critics' hidden layers in bfloat16, everything the optimiser and the
TD error see in float32 (agsa/nets.py EnsembleCritic). The option must change the arithmetic only by bfloat16's
rounding, keep the parameters and their gradients float32, and still learn."""

from __future__ import annotations

import copy

import pytest
import torch

from agsa.config import ConfigError, LearnerConfig, with_overrides
from agsa.learners import build_learner, rlpd_overrides
from agsa.nets import EnsembleCritic

RLPD_SHAPE = {"hidden": (64, 64, 64), "critic_layer_norm": True, "critic_ensemble_size": 5, "critic_target_subset": 2}


def _pair(layer_norm: bool) -> tuple[EnsembleCritic, EnsembleCritic]:
    torch.manual_seed(0)
    full = EnsembleCritic(11, 3, (64, 64, 64), n=5, layer_norm=layer_norm)
    low = EnsembleCritic(11, 3, (64, 64, 64), n=5, layer_norm=layer_norm, precision="bfloat16")
    low.load_state_dict(full.state_dict())
    return full, low


@pytest.mark.parametrize("layer_norm", [False, True])
def test_bfloat16_critic_matches_float32_up_to_rounding_and_keeps_float32_parameters(layer_norm):
    full, low = _pair(layer_norm)
    s, a = torch.randn(256, 11) * 3, torch.rand(256, 3) * 2 - 1
    q_full, q_low = full(s, a), low(s, a)
    assert q_low.dtype == torch.float32 and q_low.shape == q_full.shape == (5, 256, 1)
    assert all(p.dtype == torch.float32 for p in low.parameters())
    assert not torch.equal(q_full, q_low)  # the option does change the arithmetic
    # bfloat16 keeps 8 significant bits: each hidden layer rounds at about 0.4 %; three layers and the sums stay
    # within a few per cent of the Q values' spread.
    err = (q_full - q_low).abs().max() / q_full.std()
    assert err < 0.05
    # The gradients reach the float32 parameters (cast back), in float32, pointing the same way.
    (q_full.square().mean()).backward()
    (q_low.square().mean()).backward()
    for (name, p_full), p_low in zip(full.named_parameters(), low.parameters(), strict=True):
        assert p_low.grad is not None and p_low.grad.dtype == torch.float32, name
        cos = torch.nn.functional.cosine_similarity(p_full.grad.flatten(), p_low.grad.flatten(), dim=0)
        assert cos > 0.98, (name, float(cos))


def test_members_subset_and_deepcopy_keep_the_precision():
    _, low = _pair(True)
    target = copy.deepcopy(low)
    s, a = torch.randn(8, 11), torch.rand(8, 3)
    pick = torch.tensor([3, 1])
    assert torch.equal(target(s, a, pick), low(s, a)[pick])
    assert target.hidden_dtype == torch.bfloat16


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_rlpd_sac_with_either_precision_fits_a_known_q(precision):
    # Every transition terminal with r = -1: Q(s, a) = -1 exactly. Both precisions must fit it to well below
    # bfloat16's resolution at 1 (2^-7), since the output layer and the TD error are float32.
    cfg = with_overrides(LearnerConfig(), rlpd_overrides()["learner"] | RLPD_SHAPE | {"critic_precision": precision,
                                                                         "batch_size": 64, "lr": 1e-3})
    learner = build_learner(11, 3, cfg, torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    for _ in range(400):
        s = torch.randn(64, 11, generator=g)
        a = torch.rand(64, 3, generator=g) * 2 - 1
        learner.update(s, a, -torch.ones(64), torch.randn(64, 11, generator=g), torch.ones(64))
    s, a = torch.randn(256, 11, generator=g), torch.rand(256, 3, generator=g) * 2 - 1
    with torch.no_grad():
        q = learner.qf(s, a)
    assert (q + 1.0).abs().mean() < 0.03, float((q + 1.0).abs().mean())


def test_unknown_precision_is_a_readable_error():
    with pytest.raises(ConfigError, match="critic_precision"):
        with_overrides(LearnerConfig(), {"critic_precision": "float16"})
