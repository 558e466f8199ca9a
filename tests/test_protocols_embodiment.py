"""The cross-embodiment protocol: Panda → ALOHA and back runs, and dimension-bound detectors say n/a and why."""

from __future__ import annotations

import pytest

from harness.data import RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.protocols import Protocol, load_matrix, load_results, run_matrix

PANDA = ["maniskill:PickCube-v1", "pybullet:pick_cube"]
ALOHA = "aloha:transfer_cube"
MATRIX = f"""
name = "embodiment"
seeds = [0]
alphas = [0.2]

[stores]
main = "store"

[[protocols]]
name = "panda-to-aloha"
kind = "cross-embodiment"
store = "main"
source = {{ env = {PANDA!r} }}
target = {{ env = "{ALOHA}" }}

[[protocols]]
name = "aloha-to-panda"
kind = "cross-embodiment"
store = "main"
source = {{ env = "{ALOHA}" }}
target = {{ env = {PANDA!r} }}

[[detectors]]
id = "fail-detect"
params = {{ epochs = 2, hidden_size = 16 }}

[[detectors]]
id = "stac"

[[detectors]]
id = "action-reversal"
"""


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """Synthetic rollouts shaped like each robot's: Panda 4-d actions and 32-d states, ALOHA 14-d and 21-d."""
    root = tmp_path_factory.mktemp("embodiment")
    store = RolloutStore(root / "store", create=True)
    for index, env in enumerate(PANDA):
        store.extend(make_synthetic_rollouts(20, seed=index, policy="scripted", env=env, action_dim=4,
                                             state_emb_dim=32, action_emb_dim=4, domain=f"sim/{env.split(':')[0]}",
                                             id_prefix=env.split(":")[0]))
    store.extend(make_synthetic_rollouts(40, seed=5, policy="scripted", env=ALOHA, action_dim=14, state_emb_dim=21,
                                         action_emb_dim=14, domain="sim/aloha", id_prefix="aloha"))
    (root / "matrix.toml").write_text(MATRIX)
    return root


def test_cross_embodiment_splits_test_on_the_other_robot(workspace):
    rollouts = RolloutStore(workspace / "store").read()
    protocol = Protocol("p2a", "cross-embodiment", {"env": PANDA}, {"env": ALOHA})
    assert protocol.ood and protocol.fractions == (0.75, 0.25)
    split = protocol.split(rollouts, seed=0)
    assert {info.env for info in split.train.infos} == set(PANDA) and len(split.train) + len(split.calibration) == 40
    assert {info.env for info in split.test.infos} == {ALOHA} and split.test.shape("actions") == (14,)
    with pytest.raises(ValueError, match=r"share the environment\(s\) \['pybullet:pick_cube'\]"):
        Protocol("x", "cross-embodiment", {"env": PANDA, "success": True},
                 {"env": "pybullet:pick_cube", "success": False}).split(rollouts, seed=0)
    with pytest.raises(ValueError, match="needs target filters"):
        Protocol("x", "cross-embodiment", {"env": PANDA})


def test_the_matrix_runs_both_directions_and_bound_detectors_report_na(workspace, tmp_path):
    summary = run_matrix(load_matrix(workspace / "matrix.toml"), tmp_path / "run")
    assert summary.total == 6 and summary.counts.get("error", 0) == 0
    results = {(r.protocol, r.detector): r for r in load_results(tmp_path / "run")}
    for protocol, dims in (("panda-to-aloha", "32 vs 21"), ("aloha-to-panda", "21 vs 32")):
        bound = results[(protocol, "fail-detect")]
        assert bound.status == "n/a" and bound.kind == "cross-embodiment"
        assert f"state_emb dims {dims}" in bound.reason and "bound to the embedding space" in bound.reason
        actions = "4 vs 14" if protocol == "panda-to-aloha" else "14 vs 4"
        reversal = results[(protocol, "action-reversal")]
        assert reversal.status == "n/a" and f"actions dims {actions}: ReversalMonitor" in reversal.reason
        free = results[(protocol, "stac")]
        assert free.ok and 0 <= free.metrics["0.2"]["auc"] <= 1
