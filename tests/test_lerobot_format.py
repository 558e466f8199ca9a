"""LeRobotDataset v3.0 export and import (lerobot 0.4.4), including datasets failbench did not write."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.data import MissingFieldError, RolloutSet, RolloutValidationError
from harness.data.lerobot_format import SIDECAR, export_lerobot, import_lerobot
from harness.data.rolloutset import same_rollouts
from harness.data.synthetic import make_synthetic_rollouts


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    rollouts = make_synthetic_rollouts(5, seed=11, length=(15, 25))
    path = export_lerobot(rollouts, tmp_path_factory.mktemp("lerobot") / "ds", repo_id="test/synthetic", fps=10)
    return rollouts, path


def test_round_trip_preserves_every_field(exported):
    rollouts, path = exported
    back = import_lerobot(path)
    assert same_rollouts(rollouts, back)
    assert back[0].sampled_chunks.shape[1:] == (4, 5, 4) and back[0].state_emb.dtype == np.float32
    info = json.loads((path / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 5 and info["fps"] == 10
    assert (path / "data" / "chunk-000" / "file-000.parquet").exists()


def test_round_trip_detects_a_changed_value(exported):
    rollouts, path = exported
    back = import_lerobot(path)
    changed = RolloutSet([r.replace(actions=r.actions + 1e-3) if i == 2 else r for i, r in enumerate(back)])
    assert not same_rollouts(rollouts, changed)


def test_dataset_without_failbench_metadata_imports_with_mapping(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "action": {"dtype": "float32", "shape": (2,), "names": None},
        "observation.embedding": {"dtype": "float32", "shape": (3,), "names": None},
        "policy.embedding": {"dtype": "float32", "shape": (4,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }
    dataset = LeRobotDataset.create("lab/robot", 30, features, root=tmp_path / "real", use_videos=False)
    rng = np.random.default_rng(0)
    for episode, succeeds in enumerate([True, False]):
        for t in range(6):
            dataset.add_frame({"action": rng.normal(size=2).astype(np.float32),
                               "observation.embedding": rng.normal(size=3).astype(np.float32),
                               "policy.embedding": rng.normal(size=4).astype(np.float32),
                               "next.success": np.array([succeeds and t == 5]), "task": f"pick {episode}"})
        dataset.save_episode()
    dataset.finalize()
    rollouts = import_lerobot(tmp_path / "real", policy="pi0-real",
                              feature_names={"state_emb": "observation.embedding", "action_emb": "policy.embedding"})
    assert rollouts.episode_ids == ["real/0", "real/1"]
    assert [r.success for r in rollouts] == [True, False]
    first = rollouts[0]
    assert (first.domain, first.policy, first.task, first.length) == ("real", "pi0-real", "pick 0", 6)
    assert first.state_emb.shape == (6, 3) and first.action_emb.shape == (6, 4) and first.latent is None
    with pytest.raises(MissingFieldError) as caught:
        import_lerobot(tmp_path / "real")
    assert "failbench.state_emb" in str(caught.value) and "observation.embedding" in str(caught.value)
    assert str(tmp_path / "real") in str(caught.value)


def test_export_refuses_existing_folder_and_mixed_fields(exported, tmp_path):
    rollouts, path = exported
    with pytest.raises(FileExistsError, match="already exists"):
        export_lerobot(rollouts, path)
    mixed = RolloutSet([r.replace(latent=None) if i == 1 else r for i, r in enumerate(rollouts)])
    with pytest.raises(RolloutValidationError, match="field 'latent': is present in some episodes"):
        export_lerobot(mixed, tmp_path / "mixed")
    assert not (tmp_path / "mixed").exists()
    assert not list(tmp_path.glob(".mixed*"))


def test_sidecar_records_episode_headers(exported):
    rollouts, path = exported
    sidecar = json.loads((path / SIDECAR).read_text())
    assert sidecar["episodes"]["0"]["episode_id"] == rollouts[0].episode_id
    assert sidecar["shapes"]["sampled_chunks"] == [4, 5, 4]


def test_import_rejects_a_folder_that_is_not_a_dataset(tmp_path):
    from harness.data import StoreError

    with pytest.raises(StoreError, match="not a LeRobot dataset"):
        import_lerobot(tmp_path)
