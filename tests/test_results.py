"""The typed records of a run directory: a cell result survives its JSON, refuses what breaks the schema, and
the README's schema table is the code's."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from harness.results import RESULT_FIELDS, CellResult, RunManifest, Status
from harness.rundir import RunDirectoryError, read_run, write_cell, write_manifest

README = Path(__file__).parents[1] / "README.md"


def _header(**changes) -> CellResult:
    fields = dict(cell="abc123", status=Status.NOT_APPLICABLE, protocol="id", protocol_label="id", kind="in-domain",
                  ood=False, detector="var", detector_id="var", params={"window": 10}, seed=0, alphas=[0.2],
                  versions={"failbench": "0.1.0"}, provenance={}, floor=None, summary="a detector",
                  reason="n/a: no state_emb", stage="fit")
    return CellResult(**{**fields, **changes})


def test_a_result_round_trips_through_its_run_directory(tmp_path):
    write_manifest(tmp_path, RunManifest({"name": "m"}, "h", {"main": "f"}, {"failbench": "0.1.0"}))
    written = _header()
    write_cell(tmp_path, written, {})
    run = read_run(tmp_path)
    assert run.cells == [written] and run.ok_cells() == [] and run.manifest.matrix == {"name": "m"}
    data = json.loads((tmp_path / "cells" / "abc123" / "result.json").read_text())
    assert data["status"] == "n/a" and data["floor"] is None and "metrics" not in data and "traceback" not in data
    assert set(data) <= set(RESULT_FIELDS)


def test_a_result_missing_what_its_status_needs_is_not_written(tmp_path):
    with pytest.raises(RunDirectoryError, match=r"status 'error' lacks \['traceback'\]"):
        write_cell(tmp_path, _header(status=Status.ERROR), {})
    with pytest.raises(RunDirectoryError, match=r"status 'ok' lacks \['sizes', 'resolved_params', 'timings'"):
        write_cell(tmp_path, _header(status=Status.OK), {})
    assert not (tmp_path / "cells" / "abc123").exists()


def test_a_manifest_with_unknown_or_missing_keys_is_named(tmp_path):
    (tmp_path / "matrix.json").write_text(json.dumps({"matrix": {}, "hash": "h"}))
    with pytest.raises(RunDirectoryError, match=re.escape(f"{tmp_path / 'matrix.json'}: a run manifest holds")):
        read_run(tmp_path)


def test_the_readme_schema_table_is_the_code():
    text = README.read_text()
    table = text.split("<!-- result-schema -->")[1].split("<!-- /result-schema -->")[0]
    rows = [line.split("|")[1:4] for line in table.strip().splitlines()[2:]]
    documented = {key.strip().strip("`"): (doc.strip(), where.strip()) for key, doc, where in rows}
    expected = {}
    for name, (doc, always_for) in RESULT_FIELDS.items():
        where = ("every result" if always_for == frozenset(Status) else
                 ", ".join(status.value for status in Status if status in always_for) or "where it applies")
        expected[name] = (doc, where)
    assert documented == expected
