"""RolloutStore: exact round trips, lazy reads, filters, and errors that name file, episode and field."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from harness.data import STEP_FIELDS, RolloutStore, RolloutValidationError, StoreError
from harness.data import store as store_module
from tests.helpers import make_rollout


def test_round_trip_is_exact_for_every_field(store, rollouts):
    store.extend(rollouts)
    back = store.read()
    assert back.episode_ids == sorted(rollouts.episode_ids)
    for original in rollouts:
        loaded = store.load(original.episode_id)
        assert loaded.info() == original.info()
        for name in STEP_FIELDS:
            expected, actual = getattr(original, name), getattr(loaded, name)
            assert actual.dtype == expected.dtype
            np.testing.assert_array_equal(actual, expected)


def test_store_reopens_and_reads_lazily(store, rollouts, monkeypatch):
    store.extend(rollouts)
    reopened = RolloutStore(store.path)
    loads = []
    real = store_module._read_rollout
    monkeypatch.setattr(store_module, "_read_rollout", lambda path: loads.append(path) or real(path))
    failures = reopened.read(success=False, failure_mode="freeze")
    train, test = reopened.read().split((0.5, 0.5), seed=0)
    assert len(failures) == 2 and len(train) == 6 and loads == []
    assert failures[0].failure_mode == "freeze" and len(loads) == 1


def test_duplicate_episode_id_is_rejected(store):
    store.append(make_rollout("same"))
    with pytest.raises(RolloutValidationError, match="episode 'same': field 'episode_id': is already stored"):
        store.append(make_rollout("same"))
    assert len(store) == 1


def test_dimension_mismatch_within_a_source_is_rejected(store):
    store.append(make_rollout("a"))
    with pytest.raises(RolloutValidationError) as caught:
        store.append(make_rollout("b", action_emb=np.zeros((10, 9))))
    assert "episode 'b'" in str(caught.value) and "'a'" in str(caught.value) and caught.value.field == "action_emb"
    store.append(make_rollout("c", policy="other", action_emb=np.zeros((10, 9))))  # another source may differ
    assert len(store) == 2


def test_episode_ids_with_slashes_and_spaces_round_trip(store):
    store.append(make_rollout("real/robot 1/ep:3"))
    assert store.read().episode_ids == ["real/robot 1/ep:3"]
    assert store.episode_path("real/robot 1/ep:3").parent == store.path / "episodes"


@pytest.mark.parametrize("episode_id", [".hidden", ".", "..", "..%2E"])
def test_episode_ids_that_start_with_a_dot_are_stored_and_read_back(store, episode_id):
    """A dot-prefixed file name would be a hidden temporary to the store's readers: the id would vanish."""
    store.append(make_rollout(episode_id))
    assert len(store) == 1 and episode_id in store and store.read().episode_ids == [episode_id]
    assert store.load(episode_id).episode_id == episode_id
    assert not store.episode_path(episode_id).name.startswith(".")


def test_an_id_too_long_for_a_file_name_is_refused_naming_it(store):
    episode_id = "robot-" + "x" * 300
    named = "episode 'robot-x+….*field 'episode_id'.*too long to store.*314 bytes"
    with pytest.raises(RolloutValidationError, match=named):
        store.append(make_rollout(episode_id))
    assert len(store) == 0
    store.append(make_rollout("y" * (255 - len(".parquet"))))  # the longest id that fits is stored
    assert len(store) == 1


def test_meta_must_be_json(store):
    with pytest.raises(RolloutValidationError, match="field 'meta'"):
        store.append(make_rollout(meta={"bad": object()}))
    assert len(store) == 0


def test_missing_store_and_foreign_manifest(tmp_path):
    with pytest.raises(StoreError, match="not a failbench rollout store"):
        RolloutStore(tmp_path / "nowhere")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "failbench_store.json").write_text(json.dumps({"format": "x", "schema_version": 1}))
    with pytest.raises(StoreError, match="format is 'x'"):
        RolloutStore(tmp_path / "foreign")


def test_newer_schema_version_is_refused_naming_the_file(store):
    path = store.append(make_rollout("v"))
    table = pq.read_table(path)
    metadata = dict(table.schema.metadata)
    metadata[b"failbench.schema_version"] = b"99"
    pq.write_table(table.replace_schema_metadata(metadata), path)
    with pytest.raises(StoreError, match=r"v\.parquet: schema version 99 is not supported"):
        store.read()


def test_corrupt_file_error_names_the_file(store):
    path = store.append(make_rollout("broken"))
    path.write_bytes(b"not parquet at all")
    with pytest.raises(StoreError, match="broken.parquet: unreadable Parquet file"):
        RolloutStore(store.path).read()


def test_a_truncated_episode_is_named_and_quarantined_so_reading_and_appending_go_on(store):
    from typer.testing import CliRunner

    from harness.cli import app

    for name in ("a", "b", "c"):
        store.append(make_rollout(name))
    damaged = store.episode_path("b")
    damaged.write_bytes(damaged.read_bytes()[:-200])  # a full disk cut the file short
    with pytest.raises(StoreError, match=r"b\.parquet: unreadable Parquet file.*store check .* --repair"):
        RolloutStore(store.path).append(make_rollout("d"))
    runner = CliRunner()
    checked = runner.invoke(app, ["store", "check", str(store.path)], env={"COLUMNS": "300"})
    assert checked.exit_code == 1 and "damaged: " in checked.output and "b.parquet" in checked.output
    assert damaged.exists()  # nothing moved without --repair
    repaired = runner.invoke(app, ["store", "check", str(store.path), "--repair"], env={"COLUMNS": "300"})
    assert repaired.exit_code == 0 and "moved 1 damaged file(s)" in repaired.output, repaired.output
    kept = store.path / "quarantine" / damaged.name
    assert kept.exists() and not damaged.exists()  # set aside, not deleted
    reopened = RolloutStore(store.path)
    reopened.append(make_rollout("d"))
    assert reopened.read().episode_ids == ["a", "c", "d"] and reopened.check() == []
    assert runner.invoke(app, ["store", "check", str(store.path)]).exit_code == 0


def test_non_finite_values_written_by_another_tool_name_file_episode_field(store):
    path = store.append(make_rollout("ep-x"))
    table = pq.read_table(path)
    column = table.column("state_emb").combine_chunks()
    values = column.flatten().to_numpy().copy()
    values[17] = np.nan
    bad = pa.FixedSizeListArray.from_arrays(pa.array(values), column.type.list_size)
    index = table.schema.get_field_index("state_emb")
    pq.write_table(table.set_column(index, table.schema.field(index), bad), path)
    with pytest.raises(RolloutValidationError) as caught:
        store.load("ep-x")
    message = str(caught.value)
    assert str(path) in message and "episode 'ep-x'" in message and "'state_emb'" in message and "step(s) 3" in message


def test_store_is_readable_without_failbench(store, rollouts):
    store.extend(rollouts)
    frame = pd.read_parquet(store.path / "episodes")
    assert len(frame) == int(rollouts.lengths().sum())
    per_episode = frame.groupby("episode_id")["success"].first()
    assert per_episode.to_dict() == {r.episode_id: r.success for r in rollouts}
    first = rollouts[0]
    rows = frame[frame.episode_id == first.episode_id].sort_values("t")
    np.testing.assert_array_equal(np.stack(rows["action_emb"].to_numpy()), first.action_emb)
    shape = json.loads(pq.read_schema(store.episode_path(first.episode_id)).field("sampled_chunks").metadata[b"shape"])
    assert shape == [4, 5, 4]
