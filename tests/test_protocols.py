"""Protocols, the matrix file, and the resumable runner on a tiny synthetic store."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness import make_detector
from harness.data import RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.diagnosis import MODES
from harness.protocols import MatrixError, Protocol, expand, load_matrix, load_results, run_matrix
from harness.results import Status
from harness.rundir import RunDirectoryError, read_run

MATRIX = """
name = "tiny"
seeds = [0, 1]
alphas = [0.2, 0.3]

[stores]
main = "store"

[[protocols]]
name = "id-a"
kind = "in-domain"
store = "main"
source = { policy = "a", env = "sim:pick" }

[[protocols]]
name = "a-to-b"
kind = "cross-model"
store = "main"
source = { policy = "a", env = "sim:pick" }
target = { policy = "b" }

[[protocols]]
name = "ms-to-pb"
kind = "sim-to-real"
store = "main"
source = { domain = "sim/maniskill", policy = "a" }
target = { domain = "sim/pybullet" }

[[detectors]]
id = "var"
params = { hidden_size = 8, epochs = 2 }
sweep = { window = [10, 20] }

[[detectors]]
id = "stac"

[[detectors]]
id = "fail-detect"
params = { epochs = 2, hidden_size = 16 }
"""


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("matrix")
    store = RolloutStore(root / "store", create=True)
    common = {"length": (30, 40), "state_emb_dim": 12, "action_emb_dim": 8}
    store.extend(make_synthetic_rollouts(40, seed=0, policy="a", env="sim:pick", domain="sim/maniskill",
                                         id_prefix="a", **common))
    store.extend(make_synthetic_rollouts(30, seed=1, policy="b", env="sim:pick", domain="sim/maniskill",
                                         id_prefix="b", length=(30, 40), state_emb_dim=6, action_emb_dim=8))
    store.extend(make_synthetic_rollouts(30, seed=2, policy="a", env="pb:pick", domain="sim/pybullet",
                                         id_prefix="c", **common))
    (root / "matrix.toml").write_text(MATRIX)
    return root


def _write(tmp_path, text):
    path = tmp_path / "m.toml"
    path.write_text(textwrap.dedent(text))
    return path


def test_matrix_expands_protocol_x_variant_x_seed(workspace):
    cells = expand(load_matrix(workspace / "matrix.toml"))
    assert len(cells) == 3 * (2 + 1 + 1) * 2
    labels = {cell.detector_label for cell in cells}
    assert labels == {"var[window=10]", "var[window=20]", "stac", "fail-detect"}


def test_null_sets_parameters_to_none_in_every_variant(tmp_path):
    """TOML has no null: ``null`` names the parameters that every cell of the entry builds with None."""
    torch_init = MATRIX.replace('sweep = { window = [10, 20] }',
                                'null = ["memory_horizon", "clip"]\nsweep = { window = [10, 20] }')
    every = expand(load_matrix(_write(tmp_path, torch_init)))
    cells = [cell for cell in every if cell.detector_id == "var"]
    assert cells and all(cell.params["memory_horizon"] is None and cell.params["clip"] is None
                         and cell.params["hidden_size"] == 8 for cell in cells)
    assert make_detector("var", **cells[0].params).clip is None  # None, not var's default clip of 5
    assert {cell.params["window"] for cell in cells} == {10, 20}
    stac = next(cell for cell in every if cell.detector_id == "stac")
    assert "memory_horizon" not in stac.params


def test_a_detector_can_be_limited_to_some_protocols(tmp_path):
    limited = MATRIX.replace('id = "stac"', 'id = "stac"\nprotocols = ["a-to-b", "ms-to-pb"]')
    cells = expand(load_matrix(_write(tmp_path, limited)))
    assert {cell.protocol.name for cell in cells if cell.detector_id == "stac"} == {"a-to-b", "ms-to-pb"}
    assert {cell.protocol.name for cell in cells if cell.detector_id == "var"} == {"id-a", "a-to-b", "ms-to-pb"}
    assert len(cells) == 2 * (3 * 2 + 2 + 3)


@pytest.mark.parametrize("change, message", [
    (("id = \"stac\"", "id = \"no-such-detector\""), "unknown detector 'no-such-detector'"),
    (("store = \"main\"\nsource = { policy = \"a\", env", "store = \"other\"\nsource = { policy = \"a\", env"),
     "uses store 'other'"),
    (("alphas = [0.2, 0.3]", "alphas = [0.1, 1.5]"), "alphas must lie in"),
    (("kind = \"cross-model\"", "kind = \"cross-modal\""), "unknown protocol kind"),
    (("name = \"tiny\"", "name = \"tiny\"\nsedes = [1]"), "sedes"),
    (("id = \"stac\"", "id = \"stac\"\n\n[[detectors]]\nid = \"stac\""), "duplicate detector label"),
    (("id = \"stac\"", "id = \"stac\"\nprotocols = [\"id-b\"]"),
     r"detector 'stac' names protocols \['id-b'\] that the matrix does not define"),
    (("target = { policy = \"b\" }", "target = { polcy = \"b\" }"),
     r"protocols.1.target: unknown episode field\(s\) \['polcy'\] to filter on"),
    (("params = { epochs = 2, hidden_size = 16 }", "params = { epochs = 2, hiden_size = 16 }"),
     r"detector 'fail-detect': unknown parameter\(s\) \['hiden_size'\]; 'fail-detect' takes \[.*'hidden_size'"),
    (("sweep = { window = [10, 20] }", "null = [\"hidden_size\"]\nsweep = { window = [10, 20] }"),
     r"detector 'var': \['hidden_size'\] are both fixed in null and set in params"),
    (("sweep = { window = [10, 20] }", "null = [\"window\"]\nsweep = { window = [10, 20] }"),
     r"detector 'var': \['window'\] are both fixed in null and swept"),
    (("id = \"stac\"", "id = \"stac\"\nnull = [\"gama\"]"), r"detector 'stac': unknown parameter\(s\) \['gama'\]"),
    (("sweep = { window = [10, 20] }", "sweep = { windw = [10, 20] }"),
     r"detector 'var\[windw=10\]': unknown parameter\(s\) \['windw'\]"),
    (("sweep = { window = [10, 20] }", "sweep = { window = [10, 1] }"),
     r"detector 'var\[window=1\]' cannot be built with \{.*'window': 1\}: var needs a window of at least 2"),
])
def test_matrix_errors_name_the_problem(tmp_path, change, message):
    with pytest.raises(MatrixError, match=message):
        load_matrix(_write(tmp_path, MATRIX.replace(*change)))


def test_protocol_splits_and_labels(workspace):
    rollouts = RolloutStore(workspace / "store").read()
    in_domain = Protocol("id", "in-domain", {"policy": "a", "env": "sim:pick"}).split(rollouts, seed=0)
    assert [len(in_domain.train), len(in_domain.calibration), len(in_domain.test)] == [24, 8, 8]
    sim = Protocol("s", "sim-to-real", {"domain": "sim/maniskill", "policy": "a"}, {"domain": "sim/pybullet"})
    assert sim.label(rollouts) == "s (sim-to-sim, cross-simulator)" and sim.ood
    split = sim.split(rollouts, seed=1)
    assert {i.domain for i in split.test.infos} == {"sim/pybullet"} and len(split.test) == 30
    with pytest.raises(ValueError, match="no episode matches the target"):
        Protocol("x", "cross-model", {"policy": "a"}, {"policy": "zzz"}).split(rollouts, seed=0)
    with pytest.raises(ValueError, match="share"):
        Protocol("x", "cross-task", {"policy": "a"}, {"domain": "sim/pybullet"}).split(rollouts, seed=0)


def test_run_records_metrics_na_and_resumes(workspace, tmp_path):
    matrix = load_matrix(workspace / "matrix.toml")
    out = tmp_path / "run"
    summary = run_matrix(matrix, out)
    assert summary.total == 24 and summary.skipped == 0 and summary.counts.get("error", 0) == 0
    results = {r.slot: r for r in load_results(out)}
    assert len(results) == 24
    ok = results[("id-a", "var[window=10]", 0)]
    assert ok.status == Status.OK and set(ok.metrics) == {"0.2", "0.3"} and 0 <= ok.metrics["0.2"]["auc"] <= 1
    # the band at α = 0.2 needs 6 calibration successes: two move over from the training set
    assert ok.params["window"] == 10 and ok.sizes == {"train": 22, "calibration": 10, "test": 8,
                                                      "calibration_successes": 6, "test_successes": 4,
                                                      "moved_to_calibration": 2}
    assert ok.first_scored_step == 9 and set(ok.metrics_pointwise) == {"0.2", "0.3"}
    assert ok.metrics["0.2"]["calibration"]["successes"] == 4
    assert results[("a-to-b", "var[window=10]", 0)].params["hidden_size"] == 8  # matrix wins over OOD defaults
    assert set(results[("id-a", "stac", 1)].native) == {"0.2", "0.3"}
    na = results[("a-to-b", "fail-detect", 0)]
    assert na.status == Status.NOT_APPLICABLE and "state_emb dims 12 vs 6" in na.reason and na.metrics is None
    assert results[("ms-to-pb", "stac", 0)].protocol_label == "ms-to-pb (sim-to-sim, cross-simulator)"
    scores = pd.read_parquet(out / "cells" / ok.cell / "scores.parquet")
    assert len(scores) == 8 and set(scores["label"]) <= {0, 1} and all(len(s) >= 30 for s in scores["scores"])
    assert scores["diagnosed_mode"].isna().all()  # var's signal is not one the mode rules read
    assert (scores["failure_mode"].notna() == (scores["label"] == 1)).all()

    again = run_matrix(matrix, out)
    assert again.skipped == 24 and sum(again.counts.values()) == 0

    stale = out / "cells" / ok.cell
    result = json.loads((stale / "result.json").read_text())
    (stale / "result.json").write_text(json.dumps({**result, "status": "error", "reason": "RuntimeError: boom",
                                                   "stage": "fit", "traceback": "..."}))
    rerun = run_matrix(matrix, out)
    assert rerun.skipped == 23 and rerun.counts == {"ok": 1}
    assert json.loads((stale / "result.json").read_text())["metrics"] == ok.metrics

    (stale / "result.json").write_text("")  # damaged from outside: named, with the way back, never skipped
    named = re.escape(f"{stale / 'result.json'}: unreadable run file")
    with pytest.raises(RunDirectoryError, match=f"{named}.*delete {re.escape(str(stale))} to run that cell again"):
        run_matrix(matrix, out)
    with pytest.raises(RunDirectoryError, match=named):
        read_run(out)
    for broken, problem in (({**result, "status": "done"}, r"status 'done' is none of \['ok', 'n/a', 'error'\]"),
                            ({**result, "schema_version": 99}, "result schema version 99 is newer"),
                            ({k: v for k, v in result.items() if k != "metrics"},
                             r"a cell result with status 'ok' lacks \['metrics'\]"),
                            ({**result, "metrix": {}}, r"unknown key\(s\) \['metrix'\] in a schema-1 cell result")):
        (stale / "result.json").write_text(json.dumps(broken))  # every result is checked against the schema
        with pytest.raises(RunDirectoryError, match=re.escape(str(stale / "result.json")) + ": " + problem):
            read_run(out)


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _metrics(out):
    return {r.cell: (r.status, r.metrics, r.native) for r in load_results(out)}


def _small_matrix(workspace, tmp_path):
    return load_matrix(_write(tmp_path, MATRIX.replace("seeds = [0, 1]", "seeds = [0]").replace(
        'main = "store"', f'main = "{workspace / "store"}"').replace(
        'id = "fail-detect"',
        'id = "grad"\nparams = { hidden_size = 8, epochs = 2 }\n\n[[detectors]]\nid = "fail-detect"')))


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_executors_give_the_serial_results(workspace, tmp_path, executor, request):
    if executor == "ray":
        request.getfixturevalue("ray_cluster")
    matrix = _small_matrix(workspace, tmp_path)
    serial, parallel = tmp_path / "serial", tmp_path / executor
    run_matrix(matrix, serial, workers=1)
    summary = run_matrix(matrix, parallel, executor=executor, workers=2)
    assert summary.total == 15 and summary.counts.get("error", 0) == 0
    assert _metrics(serial) == _metrics(parallel) and len(_metrics(serial)) == 15
    for cell, (status, _, _) in _metrics(serial).items():
        if status != "ok":
            continue
        assert (pd.read_parquet(serial / "cells" / cell / "scores.parquet").equals(
            pd.read_parquet(parallel / "cells" / cell / "scores.parquet")))


def _one_cell_matrix(workspace, tmp_path, protocol: str, detector: str):
    """A matrix of one seed and one α: ``protocol`` (name, kind, target) on policy a's sim:pick episodes."""
    store = workspace / "store"
    return load_matrix(_write(tmp_path, f"""name = "one-cell"\nseeds = [0]\nalphas = [0.2]
[stores]\nmain = "{store}"
[[protocols]]\n{protocol}\nstore = "main"\nsource = {{ policy = "a", env = "sim:pick" }}
[[detectors]]\n{detector}
"""))


class _Exploding:
    """A detector whose fit raises the exception its ``kind`` names: errors of two kinds for the CLI."""

    def __init__(self, kind: str = "runtime") -> None:
        self.kind = kind

    def get_params(self):
        return {"kind": self.kind}

    def fit(self, train, *, seed=0):
        raise {"runtime": RuntimeError, "lookup": LookupError}[self.kind](f"{self.kind} failure on purpose")


def test_run_exits_nonzero_and_names_the_first_error_of_each_kind(workspace, tmp_path):
    import harness
    from typer.testing import CliRunner

    from harness.cli import app

    harness.register("detectors", "exploding-test", _Exploding)
    matrix = _write(tmp_path, (workspace / "matrix.toml").read_text().split("[[detectors]]")[0].replace(
        'main = "store"', f'main = "{workspace / "store"}"') + '[[detectors]]\nid = "exploding-test"\n'
                    'sweep = { kind = ["runtime", "lookup"] }\n')
    result = CliRunner().invoke(app, ["run", str(matrix), "--out", str(tmp_path / "run")], terminal_width=200)
    assert result.exit_code == 1, result.output
    assert "12 cell(s) errored (2 kind(s)); the first of each:" in result.output
    assert "RuntimeError in 6 cell(s) at the fit stage" in result.output
    assert "LookupError in 6 cell(s) at the fit stage" in result.output
    assert "runtime failure on purpose" in result.output and "lookup failure on purpose" in result.output
    assert result.output.count("result.json") == 2


def test_rerun_hits_the_signal_cache(workspace, tmp_path, monkeypatch):
    monkeypatch.setenv("FAILBENCH_CACHE", str(tmp_path / "cache"))
    matrix = _one_cell_matrix(workspace, tmp_path, 'name = "id-a"\nkind = "in-domain"',
                              'id = "tri-info"\nparams = { projection = "pca", window = 10, k = 3, hidden_size = 8, '
                              'epochs = 2 }')
    run_matrix(matrix, tmp_path / "first")
    run_matrix(matrix, tmp_path / "second")
    (first,), (second,) = load_results(tmp_path / "first"), load_results(tmp_path / "second")
    lookups = first.signal_cache["hits"] + first.signal_cache["misses"]
    assert first.signal_cache["misses"] >= first.sizes["train"]  # every training rollout computed once
    assert second.signal_cache == {"hits": lookups, "misses": 0}
    assert second.metrics == first.metrics
    table = pd.read_parquet(tmp_path / "first" / "cells" / first.cell / "scores.parquet")
    assert table["diagnosed_mode"].isin(MODES).all() and len(table) == first.sizes["test"]
    fired = table["alarm_step"].notna()
    assert (table.loc[fired, "alarm_step"] < table.loc[fired, "length"]).all()


def test_cells_of_a_run_share_a_fitted_projection_and_their_numbers_do_not_change(workspace, tmp_path):
    """tri-info and its summary floor fit the same projection on the same training rollouts: the run fits it
    once (one file in the run's projection cache) and the floor's cell equals the one it gives alone."""
    protocol = 'name = "a-to-b"\nkind = "cross-model"\ntarget = { policy = "b" }'
    shared = 'projection = "pca", window = 10, k = 3'
    both = _one_cell_matrix(workspace, tmp_path, protocol, f'id = "tri-info"\nparams = {{ {shared}, hidden_size = 8, '
                            f'epochs = 2 }}\n[[detectors]]\nid = "tri-info-summary"\nparams = {{ {shared} }}')
    run_matrix(both, tmp_path / "both")
    cached = sorted((tmp_path / "both" / "cache" / "projections").glob("*.pt"))
    assert len(cached) == 2  # policy a's training rollouts, and policy b's test source refitted out of domain
    alone = _one_cell_matrix(workspace, tmp_path, protocol, f'id = "tri-info-summary"\nparams = {{ {shared} }}')
    run_matrix(alone, tmp_path / "alone")
    (floor_alone,) = load_results(tmp_path / "alone")
    floor_shared = next(r for r in load_results(tmp_path / "both") if r.detector_id == "tri-info-summary")
    assert floor_shared.metrics == floor_alone.metrics and floor_shared.metrics


def test_planned_cells_take_turns_over_their_splits_so_that_neighbours_share_no_projection(workspace, tmp_path):
    """The plan holds every cell of the matrix once, in round-robin over (protocol, seed): the first cells are
    one of each group, and within a group the matrix's own order is kept."""
    from harness.protocols.runner import plan

    matrix = load_matrix(workspace / "matrix.toml")
    tasks, done = plan(matrix, tmp_path / "run")
    groups = [(task.cell.protocol.name, task.cell.seed) for task in tasks]
    distinct = len(set(groups))
    assert done == 0 and distinct == 6  # 3 protocols x 2 seeds
    assert sorted(task.cell.slot for task in tasks) == sorted(cell.slot for cell in expand(matrix))
    assert len(set(groups[:distinct])) == distinct
    for group in set(groups):
        in_plan = [task.cell.slot for task in tasks if (task.cell.protocol.name, task.cell.seed) == group]
        assert in_plan == [cell.slot for cell in expand(matrix) if (cell.protocol.name, cell.seed) == group]


def test_run_rejects_unknown_executor(workspace, tmp_path):
    with pytest.raises(ValueError, match="executor must be one of"):
        run_matrix(load_matrix(workspace / "matrix.toml"), tmp_path / "x", executor="slurm")


def test_a_single_class_test_set_is_not_applicable(workspace, tmp_path):
    matrix = _one_cell_matrix(workspace, tmp_path,
                              'name = "to-failures"\nkind = "cross-model"\ntarget = { policy = "b", success = false }',
                              'id = "var"\nparams = { hidden_size = 8, epochs = 1 }')
    summary = run_matrix(matrix, tmp_path / "run")
    (result,) = load_results(tmp_path / "run")
    assert summary.counts == {"n/a": 1} and "holds only failures" in result.reason and result.stage == "split"


def test_a_training_set_without_an_outcome_fit_needs_is_na(workspace, tmp_path):
    """var's GRU needs both outcomes (n/a on successes alone); FAIL-Detect learns from successes (it runs)."""
    successes_only = 'name = "successes-to-pb"\nkind = "sim-to-real"\ntarget = { domain = "sim/pybullet" }'
    for detector, status in (('id = "var"\nparams = { hidden_size = 8, epochs = 1 }', "n/a"),
                             ('id = "fail-detect"\nparams = { epochs = 1, hidden_size = 16 }', "ok")):
        matrix = _one_cell_matrix(workspace, tmp_path, successes_only, detector)
        matrix = matrix.model_copy(update={"protocols": [matrix.protocols[0].model_copy(
            update={"source": {"policy": "a", "env": "sim:pick", "success": True}})]})
        out = tmp_path / status.replace("/", "")
        run_matrix(matrix, out)
        (result,) = load_results(out)
        assert result.status == status, result.reason
    assert result.sizes["train"] > 0
    (refused,) = load_results(tmp_path / "na")
    assert refused.stage == "fit" and refused.reason == ("n/a: var trains on successes and failures, and the training "
                                                         f"set holds only successes ({refused.sizes['train']} "
                                                         "episodes)")


def test_each_stage_of_a_cell_runs_alone(workspace, tmp_path):
    from harness.protocols.cells import (
        STAGES,
        CellRun,
        calibrate_stage,
        evaluate_stage,
        fit_stage,
        new_result,
        score_stage,
        split_stage,
    )

    assert [name for name, _ in STAGES] == ["split", "fit", "score", "calibrate", "evaluate", "diagnose", "time"]
    matrix = _one_cell_matrix(workspace, tmp_path, 'name = "id-a"\nkind = "in-domain"',
                              'id = "var"\nparams = { window = 10, hidden_size = 8, epochs = 1 }')
    (cell,) = expand(matrix)
    run = CellRun(cell, RolloutStore(workspace / "store").read(), new_result(cell, "key", None, "id-a"))
    split_stage(run)
    assert run.result.sizes["test"] == len(run.split.test) and run.detector is None
    fit_stage(run)
    assert run.detector.is_fitted() and run.result.timings["fit_s"] > 0
    score_stage(run)
    assert len(run.cut_test) == len(run.split.test) and run.result.first_scored_step == 9  # W = 10
    calibrate_stage(run)
    assert set(run.thresholds) == {"band", "pointwise"} and list(run.thresholds["band"]) == [0.2]
    evaluate_stage(run)
    assert 0 <= run.result.metrics["0.2"]["auc"] <= 1 and len(run.columns["alarm_step"]) == len(run.split.test)


def _children(pid: int) -> list[int]:
    """Live child processes of ``pid`` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def test_workers_end_when_the_runner_is_killed(workspace, tmp_path):
    runner = subprocess.Popen([str(Path(sys.executable).with_name("failbench")), "run", str(workspace / "matrix.toml"),
                               "--out", str(tmp_path / "run"), "--workers", "2"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(_children(runner.pid)) < 3 and time.monotonic() < deadline:  # two workers and a resource tracker
            time.sleep(0.2)
        workers = _children(runner.pid)
        assert len(workers) >= 3, "the runner never started its worker pool"
        time.sleep(3)  # let the workers pick up cells
    finally:
        runner.kill()
        runner.wait()
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)], "workers outlived the killed runner"


def test_an_alpha_the_calibration_set_cannot_support_is_na_not_an_error():
    from harness.data import NotApplicableError
    from harness.protocols.cells import calibrate_alphas

    curves = [np.linspace(0, 1, 20) + i / 100 for i in range(10)]  # 10 successes: the band needs 27 / 13 / 6
    thresholds, not_applicable = calibrate_alphas(curves, (0.05, 0.1, 0.2))
    assert sorted(thresholds) == [0.2] and list(not_applicable) == ["0.05", "0.1"]
    assert "i.e. 27 successes with a scored step; got 10" in not_applicable["0.05"]
    with pytest.raises(NotApplicableError, match="i.e. 27 successes"):
        calibrate_alphas(curves, (0.05,))
    # the pointwise rule needs 19 and 9: it supports α = 0.1 too, and a rule with no α left is not the cell's n/a
    pointwise, not_pointwise = calibrate_alphas(curves, (0.05, 0.1, 0.2), "pointwise")
    assert sorted(pointwise) == [0.1, 0.2] and "needs at least 19" in not_pointwise["0.05"]
    assert calibrate_alphas(curves, (0.05,), "pointwise") == ({}, {"0.05": not_pointwise["0.05"]})


def test_a_native_rule_that_cannot_calibrate_an_alpha_leaves_only_that_alpha_out():
    from harness.detect.conformal import CalibrationSizeError
    from harness.protocols.cells import _native_metrics

    class BandNeedsMany:
        def calibrate_native(self, calibration, *, alpha):
            if alpha < 0.1:
                raise CalibrationSizeError(f"alpha={alpha} needs at least 19")

        def native_alarm_steps(self, test):
            return [3 if info.success is False else None for info in test.infos]

    test = make_synthetic_rollouts(10, seed=0)
    shortest = {info.task: 40 for info in test.infos}
    metrics, not_applicable = _native_metrics(BandNeedsMany(), test, test, (0.05, 0.1, 0.2), shortest)
    assert sorted(metrics) == ["0.1", "0.2"] and not_applicable == {"0.05": "alpha=0.05 needs at least 19"}
    assert metrics["0.1"]["tpr"] == 1.0 and metrics["0.1"]["tnr"] == 1.0


def test_the_readme_documents_every_matrix_key():
    from harness.protocols.matrix import DetectorConfig, Matrix, ProtocolConfig

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    documented = set(re.findall(r"^\| `(\w+)` \| `?(top|\[\[protocols\]\]|\[\[detectors\]\])`? \|", readme, re.M))
    documented |= {(name, "top") for name in re.findall(r"^\| `\[(\w+)\]` \| top \|", readme, re.M)}
    expected = {(name, "top") for name in Matrix.model_fields if name not in ("root", "protocols", "detectors")}
    expected |= {(name, "[[protocols]]") for name in ProtocolConfig.model_fields}
    expected |= {(name, "[[detectors]]") for name in DetectorConfig.model_fields}
    assert expected == documented


def test_local_cells_get_their_share_of_the_cores_for_independent_fits(monkeypatch):
    """With one worker a local cell fits its independent models on every core (the task carries the share, so
    pool workers get theirs the same way)."""
    import os

    from harness.protocols import runner

    cores = len(os.sched_getaffinity(0))
    monkeypatch.setattr(runner, "execute_task", lambda task: task.fit_threads)
    tasks = [runner.Task(cell=None, key=f"k{i}", store=Path("s"), out=Path("o"), provenance={}) for i in range(2)]
    assert [threads for _, threads in runner._local_outcomes(tasks, 1)] == [cores, cores]
    assert tasks[0].fit_threads == 1  # the planned tasks themselves are unchanged
