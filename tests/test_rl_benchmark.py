"""The normalised score of ``fourrrr.rl.benchmark`` (issue 26, item 3): 0 is the base, 100 its
target-only floor; a policy that adds nothing scores 0 exactly, the shipped policy scores what its
held-out errors say, the same bits on every run, and the command refuses a policy of another env."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fourrrr.io.shipped import shipped_model
from fourrrr.rl.benchmark import main, score_policy
from fourrrr.rl.policy import RLCompensator
from fourrrr.rl.policy_file import load_policy

APPROACHES = 4  # the protocol's 20 in the docs' figures; 4 keep the test to seconds


class _Still:
    """A policy that never corrects: its actions are zero."""

    def predict(self, obs, deterministic=True):
        return np.zeros((np.atleast_2d(obs).shape[0], 4), dtype=np.float32), None


@pytest.fixture(scope="module")
def shipped():
    return load_policy(shipped_model("rl_policy.json"))


def test_a_policy_that_adds_nothing_scores_zero(shipped):
    still = RLCompensator(_Still(), shipped.base, shipped.action_scale_rad, shipped.meta)
    r = score_policy(still, seeds=(0, 1), approaches=APPROACHES, backend="analytic")
    assert r.policy_um == r.base_um and r.score == 0.0 and r.score_se == 0.0
    assert 0.0 < r.floor_um < r.base_um  # a target-only model has something to remove, not everything


def test_the_shipped_policy_scores_what_its_errors_say_and_the_same_bits_twice(shipped):
    a = score_policy(shipped, seeds=(0, 1, 2), approaches=APPROACHES, backend="analytic")
    b = score_policy(shipped, seeds=(0, 1, 2), approaches=APPROACHES, backend="analytic")
    assert a.to_dict() == b.to_dict()
    for row in a.per_seed:
        want = 100.0 * (row["base_um"] - row["policy_um"]) / (row["base_um"] - row["floor_um"])
        assert row["score"] == pytest.approx(want, rel=1e-12)
    scores = [row["score"] for row in a.per_seed]
    assert a.score == pytest.approx(np.mean(scores), rel=1e-12)
    assert a.score_se == pytest.approx(np.std(scores, ddof=1) / math.sqrt(3), rel=1e-12)
    assert a.score > 0.0  # the shipped policy beats its base (docs/rl.md: +8.7 %)
    assert a.training_measurements == shipped.meta["budget"]["measurements"]
    assert a.protocol_measurements == 3 * 2 * 8 * APPROACHES * 2


def test_the_command_prints_the_score_and_writes_its_figures(tmp_path, capsys):
    out = tmp_path / "score.json"
    policy = str(shipped_model("rl_policy.json"))
    argv = ["--policy", policy, "--seeds", "0", "1", "--approaches", "3", "--backend", "analytic", "--json", str(out)]
    assert main(argv) == 0
    line = capsys.readouterr().out.splitlines()[0]
    figures = json.loads(out.read_text())
    assert f"normalised score {figures['score']:.1f} ± {figures['score_se']:.1f}" in line
    assert "to train" in line and figures["env_id"] == "FourRRR-v0"


def test_a_policy_of_another_env_or_a_bad_option_is_one_line(capsys):
    policy = str(shipped_model("rl_policy.json"))
    assert main(["--policy", policy, "--env", "PlanarRRR-v0", "--approaches", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a policy of FourRRR-v0" in err
    with pytest.raises(SystemExit) as usage:
        main(["--policy", policy, "--approaches", "1_0"])
    assert usage.value.code == 2


def test_one_seed_has_no_standard_error_and_its_json_says_null(tmp_path, capsys):
    out = tmp_path / "one.json"
    policy = str(shipped_model("rl_policy.json"))
    assert (
        main(["--policy", policy, "--seeds", "0", "--approaches", "2", "--backend", "analytic", "--json", str(out)])
        == 0
    )
    assert "± n/a" in capsys.readouterr().out
    assert json.loads(out.read_text())["score_se"] is None
