"""The unseen-task protocol: tasks are dealt into folds, a held-out task never reaches training or calibration,
seeds 0 .. folds-1 hold every task out once, and results name each set's tasks."""

from __future__ import annotations

import pytest

from harness.data import RolloutSet, RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.protocols import Protocol, load_matrix, load_results, run_matrix

TASKS = [f"task-{index}" for index in range(7)]
MATRIX = """
name = "unseen"
seeds = [0, 1, 2]
alphas = [0.2]

[stores]
main = "store"

[[protocols]]
name = "held-out tasks"
kind = "unseen-task"
store = "main"
source = { policy = "multitask" }
folds = 3

[[detectors]]
id = "var"
params = { window = 5, hidden_size = 8 }
"""


def _rollouts() -> RolloutSet:
    return RolloutSet.concat(*(make_synthetic_rollouts(12, seed=index, policy="multitask", env=f"sim:{task}",
                                                       id_prefix=task) for index, task in enumerate(TASKS)))


@pytest.fixture(scope="module")
def rollouts() -> RolloutSet:
    return _rollouts()


def _tasks(part: RolloutSet) -> set[str]:
    return {info.task for info in part.infos}


@pytest.mark.parametrize("seed", range(9))
def test_a_held_out_task_never_reaches_training_or_calibration(rollouts, seed):
    split = Protocol("u", "unseen-task", {"policy": "multitask"}).split(rollouts, seed, min_calibration_successes=10)
    held_out = set(split.held_out_tasks)
    assert _tasks(split.test) == held_out and held_out
    assert not (_tasks(split.train) | _tasks(split.calibration)) & held_out
    assert _tasks(split.train) | _tasks(split.calibration) | held_out == set(TASKS)
    assert len(split.test) == 12 * len(held_out)  # every episode of a held-out task is tested
    assert len(split.train) + len(split.calibration) == 12 * (len(TASKS) - len(held_out))


def test_seeds_of_one_round_hold_every_task_out_once_and_rounds_deal_anew(rollouts):
    protocol = Protocol("u", "unseen-task", {"policy": "multitask"}, folds=3)
    first = [protocol.held_out_tasks(TASKS, seed) for seed in range(3)]
    assert sorted(task for fold in first for task in fold) == sorted(TASKS)
    assert sorted(len(fold) for fold in first) == [2, 2, 3]
    second = [protocol.held_out_tasks(TASKS, seed) for seed in range(3, 6)]
    assert sorted(task for fold in second for task in fold) == sorted(TASKS) and set(first) != set(second)
    assert protocol.held_out_tasks(list(reversed(TASKS)), 1) == first[1]  # the order episodes come in is irrelevant
    assert protocol.ood and protocol.fractions == (0.75, 0.25)


@pytest.mark.parametrize("kwargs, message", [
    ({"target": {"policy": "other"}}, "tests on the source's held-out tasks; give it source filters only"),
    ({"folds": 1}, "needs folds >= 2, got 1"),
    ({"folds": 8}, r"the source holds 7 task\(s\) .*too few for 8 folds"),
])
def test_unseen_task_errors_name_the_problem(rollouts, kwargs, message):
    with pytest.raises(ValueError, match=message):
        Protocol("u", "unseen-task", {"policy": "multitask"}, **kwargs).split(rollouts, 0)


def test_folds_belong_to_unseen_task_protocols_only():
    with pytest.raises(ValueError, match="folds applies to unseen-task protocols only, not in-domain"):
        Protocol("x", "in-domain", {"policy": "multitask"}, folds=3)


def test_a_matrix_run_records_each_sets_tasks(tmp_path):
    RolloutStore(tmp_path / "store", create=True).extend(_rollouts())
    (tmp_path / "matrix.toml").write_text(MATRIX)
    summary = run_matrix(load_matrix(tmp_path / "matrix.toml"), tmp_path / "run")
    assert summary.counts.get("error", 0) == 0
    results = sorted(load_results(tmp_path / "run"), key=lambda result: result.seed)
    assert [result.kind for result in results] == ["unseen-task"] * 3
    held_out = [result.tasks["held_out"] for result in results]
    assert sorted(task for fold in held_out for task in fold) == TASKS
    for result in results:
        assert result.tasks["test"] == result.tasks["held_out"]
        assert not set(result.tasks["train"] + result.tasks["calibration"]) & set(result.tasks["held_out"])
