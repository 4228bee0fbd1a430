"""The judgement refactor changed no participant's behaviour: the same seeds give the same actions and answers
over 500 steps for every shipped profile as the code before it (golden traces written at commit b18d421 by
tests/agsa/participant_trace.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.agsa.participant_trace import METADRIVE, MUJOCO, trace

GOLDEN = json.loads((Path(__file__).with_name("data") / "participant_traces.json").read_text())


def _same(name: str) -> None:
    got, want = trace(name), GOLDEN[name]
    for key in ("evaluations", "truths", "reasons", "wants", "preferences"):
        assert got[key] == want[key], f"{name}: {key} differ"
    # The answers above are exact; the actions are float32 MLP outputs fed through MuJoCo for 500 steps, whose last
    # bits depend on the CPU's matmul kernels (the traces were recorded on another machine; on an AMD EPYC they
    # differ by up to 1.5e-4, growing along the trajectory). Any change of behaviour (another noise draw, another
    # expert, another delay) moves them by 1e-2 or more.
    np.testing.assert_allclose(np.array(got["actions"]), np.array(want["actions"]), rtol=0, atol=1e-3)
    assert len(got["actions"]) == len(want["actions"]) > 200


@pytest.mark.parametrize("name", MUJOCO)
def test_mujoco_participants_act_and_answer_as_before(name: str):
    pytest.importorskip("mujoco")
    _same(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", METADRIVE)
def test_driving_participants_act_and_answer_as_before(name: str):
    _same(name)
