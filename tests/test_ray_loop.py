"""The Ray loop that collect and run share: results in, a hung task cancelled as a timeout, a dead worker
reported as a crash, the others unaffected; and a lost cell recorded as that cell's error."""

from __future__ import annotations

import os
import time

import pytest

from harness.ray_loop import TaskFailure, ray_imap


def _behave(seconds: float) -> float:
    """Sleep ``seconds`` and return them; a negative number kills the worker."""
    if seconds < 0:
        os._exit(1)
    time.sleep(seconds)
    return seconds


def test_a_cluster_the_loop_started_is_shut_down():
    """Before the module's cluster fixture starts one: the loop starts its own and shuts it down."""
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    assert dict(ray_imap(_behave, [0.0], workers=1)) == {0: 0.0}
    assert not ray.is_initialized()


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_timeouts_and_crashes_are_the_tasks_failures(ray_cluster):
    outcomes = dict(ray_imap(_behave, [0.0, 60.0, -1.0, 0.1], workers=2, timeout_s=8.0))
    assert outcomes[0] == 0.0 and outcomes[3] == 0.1
    assert isinstance(outcomes[1], TaskFailure) and outcomes[1].kind == "timeout"
    assert "did not finish within 8 s" in outcomes[1].message and 8.0 <= outcomes[1].duration_s < 30
    assert isinstance(outcomes[2], TaskFailure) and outcomes[2].kind == "crash"
    assert ray_cluster.is_initialized()  # a session the caller opened stays open


def test_a_lost_cell_is_an_error_of_that_cell(tmp_path):
    from harness.data import RolloutStore
    from harness.data.synthetic import make_synthetic_rollouts
    from harness.protocols.matrix import expand, load_matrix
    from harness.protocols.runner import Task, lost_cell
    from harness.rundir import read_results, write_cell

    RolloutStore(tmp_path / "store", create=True).extend(make_synthetic_rollouts(6, seed=0))
    (tmp_path / "m.toml").write_text(f'name = "m"\nseeds = [0]\nalphas = [0.2]\n[stores]\nmain = "{tmp_path}/store"\n'
                                     '[[protocols]]\nname = "id"\nkind = "in-domain"\nstore = "main"\n'
                                     '[[detectors]]\nid = "var"\n')
    (cell,) = expand(load_matrix(tmp_path / "m.toml"))
    outcome = lost_cell(Task(cell, "k1", tmp_path / "store", tmp_path / "run", {}),
                        TaskFailure("timeout", "did not finish within 5 s; Ray task cancelled", 5.0))
    write_cell(tmp_path / "run", outcome.result, outcome.columns)
    (result,) = read_results(tmp_path / "run")
    assert result.status == "error" and result.stage == "timeout" and result.detector == "var"
    assert result.reason == "cell did not finish within 5 s; Ray task cancelled" and not result.finished
