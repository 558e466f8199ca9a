"""The published benchmark suites' matrices stay valid: every detector id, parameter, protocol kind and filter
key in benchmarks/suites/*.toml is one the code accepts (checked without their stores, which runs make)."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.protocols import expand, load_matrix

SUITES = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "suites").glob("*.toml"))


@pytest.mark.parametrize("suite", SUITES, ids=[path.stem for path in SUITES])
def test_every_suite_matrix_loads_and_expands(suite):
    matrix = load_matrix(suite)
    cells = expand(matrix)
    assert cells and {cell.protocol.name for cell in cells} == {protocol.name for protocol in matrix.protocols}


def test_the_metaworld_suite_runs_every_detector_on_its_unseen_task_protocols():
    matrix = load_matrix(next(path for path in SUITES if path.stem == "metaworld"))
    unseen = {protocol.name for protocol in matrix.protocols if protocol.kind == "unseen-task"}
    ran = {cell.detector_id for cell in expand(matrix) if cell.protocol.name in unseen}
    assert len(unseen) == 2 and ran == _built_in_detectors() - _ablations()


def _built_in_detectors() -> set[str]:
    """The detector ids failbench's own plugin registers (other tests register more at run time)."""
    from plugins import detectors

    return {spec.id for spec in detectors.failbench_register_detectors()}


def _ablations() -> set[str]:
    """Detector ids that are ablations of another detector (one metric, all eight, a logistic regression)."""
    return {name for name in _built_in_detectors() if name.startswith("info:")} | {"tri-info-8", "logreg"}
