"""The failbench command line, in process (typer's runner) and as the installed console script."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
from typer.testing import CliRunner

import harness
from harness.cli import app
from harness.data import RolloutStore
from harness.data.synthetic import make_synthetic_rollouts

FAILBENCH = Path(sys.executable).parent / "failbench"
ROOT = Path(__file__).parents[1]
runner = CliRunner()


def _invoke(*args):
    result = runner.invoke(app, list(args), env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    return " ".join(re.sub("[│┃]", " ", result.output).split())


def _script(*args, timeout=120):
    return subprocess.run([str(FAILBENCH), *args], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, COLUMNS="300"))


def test_version_from_the_installed_script():
    result = _script("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"failbench {harness.__version__}"
    assert harness.__version__ == "0.1.0"


def test_list_shows_every_kind():
    output = _invoke("list")
    assert all(kind in output for kind in ("detectors", "envs", "policies", "report_sections"))
    assert "tri-info-studies" in _invoke("list", "report_sections")
    assert "envs" in _invoke("list", "envs") and "policies" not in _invoke("list", "envs")


def test_list_filters_by_id_and_fits_a_narrow_terminal():
    result = runner.invoke(app, ["list", "detectors", "--id", "tri-info*"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    rows = [line for line in result.output.splitlines() if line.startswith("│")]
    ids = [line.split("│")[1].strip() for line in rows if line.split("│")[1].strip()]
    assert ids == ["tri-info", "tri-info-8", "tri-info-summary"]
    assert len(rows) <= 3 * len(ids) and max(len(line) for line in result.output.splitlines()) <= 80
    assert f"failbench {harness.__version__}" in result.output and "requires" not in result.output
    assert "requires" in _invoke("list", "detectors", "--id", "var")  # a wide terminal has room for them


def test_list_rejects_an_unknown_kind():
    result = runner.invoke(app, ["list", "robots"])
    assert result.exit_code == 2 and "kind must be one of" in result.output


def test_inspect_summarises_sources_dims_and_failure_modes(tmp_path):
    store = RolloutStore(tmp_path / "store", create=True)
    store.extend(make_synthetic_rollouts(6, seed=0, policy="act", failure_rate=0.5))
    store.extend(make_synthetic_rollouts(4, seed=1, policy="diffusion", action_emb_dim=64, domain="real",
                                         failure_rate=0.25, id_prefix="d"))
    output = _invoke("inspect", str(tmp_path / "store"))
    assert "10 episodes" in output
    assert "act synthetic:reach sim/synthetic 6 50%" in output
    assert "diffusion synthetic:reach real 4 75%" in output
    assert "drift 1, freeze 1, phantom_grasp 1" in output and "4x5x4" in output and " 64 " in output


def test_export_then_import_through_the_cli(tmp_path):
    store = RolloutStore(tmp_path / "store", create=True)
    store.extend(make_synthetic_rollouts(3, seed=4, length=(10, 12)))
    output = _invoke("export-lerobot", str(tmp_path / "store"), "--out", str(tmp_path / "ds"), "--fps", "15")
    assert "exported 3 episode(s)" in output
    output = _invoke("import-lerobot", str(tmp_path / "ds"), "--out", str(tmp_path / "back"))
    assert "imported 3 episode(s)" in output
    assert RolloutStore(tmp_path / "back").read().episode_ids == store.read().episode_ids
    output = _invoke("import-lerobot", str(tmp_path / "ds"), "--out", str(tmp_path / "back"))
    assert "imported 0 episode(s)" in output and "(3 already there)" in output


def test_import_rejects_a_malformed_feature_mapping(tmp_path):
    result = runner.invoke(app, ["import-lerobot", str(tmp_path), "--out", str(tmp_path / "s"), "--feature", "oops"])
    assert result.exit_code == 2 and "FIELD=FEATURE" in result.output


def test_errors_are_reported_without_a_traceback(tmp_path):
    result = _script("inspect", str(tmp_path))
    assert result.returncode == 2
    assert "error:" in result.stdout and "not a failbench rollout store" in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


def test_every_command_reports_bad_input_through_the_one_handler(tmp_path):
    """Each command given a folder that is not what it reads, or a bad count: one ``error:`` line, exit 2, no
    exception left to the caller (typer's runner sees the handler's exit, not failbench's error)."""
    missing = tmp_path / "nowhere"
    commands = [["inspect", missing], ["store", "check", missing], ["report", tmp_path], ["publish", tmp_path,
                "--out", tmp_path / "board"], ["dashboard", tmp_path], ["run", missing, "--out", tmp_path / "run"],
                ["export-lerobot", missing, "--out", tmp_path / "ds"],
                ["collect", "--env", "synthetic:reach", "--policy", "scripted", "--episodes", "0", "--out",
                 tmp_path / "store"]]
    for command in commands:
        result = runner.invoke(app, list(map(str, command)), env={"COLUMNS": "300"})
        assert result.exit_code == 2 and isinstance(result.exception, SystemExit), (command, result.output)
        errors = [line for line in result.output.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and "Traceback" not in result.output, (command, result.output)
    assert not (tmp_path / "board").exists() and not (tmp_path / "run").exists()


def test_demo_runs_end_to_end_and_resumes(tmp_path):
    out = tmp_path / "demo"
    first = _script("demo", "--out", str(out), timeout=1200)
    assert first.returncode == 0, first.stdout + first.stderr
    assert "round trip store -> LeRobot -> store: identical" in first.stdout
    for written in ("200 written now", "60 written now", "20 written now"):
        assert written in first.stdout
    cells = first.stdout.split("matrix cells:")[1].splitlines()[0]
    assert "0 already finished" in cells and "error" not in cells and "leaderboard: file://" in first.stdout
    for page in ("leaderboard/index.html", "leaderboard/README.md", "leaderboard/dashboards/gallery.png",
                 "leaderboard/report/ba_in-domain-scripted.png", "checkpoints/act-sweep-into/config.json"):
        assert (out / page).stat().st_size > 0, page
    readme = (out / "leaderboard" / "README.md").read_text()
    assert "tri-info" in readme and "miniature" in readme and "This is a miniature" in first.stdout
    # The quickstart's promise: a source with a high ceiling, on which the ranking's intervals separate.
    ranking = pd.read_csv(out / "leaderboard" / "report" / "ranking.csv").query("kind == 'in-domain'")
    assert ranking.set_index("detector").loc["oracle", "auc"] >= 0.8
    ranked = ranking.dropna(subset=["rank"]).sort_values("rank")
    assert ranked["auc_low"].iloc[0] > ranked["auc_high"].iloc[-1], ranked
    second = _script("demo", "--out", str(out), timeout=1200)
    assert second.returncode == 0, second.stdout + second.stderr
    assert second.stdout.count(" 0 written now") == 3 and "18 already finished" in second.stdout

    walked = _plugin_walkthrough(out, tmp_path / "fresh")
    assert walked.returncode == 0, walked.stdout + walked.stderr
    text = walked.stdout
    assert "failbench-example 0.1.0" in text and "embedding-jerk passes all 13 conformance checks" in text
    assert "8 cells: 0 already finished, ran 8 (8 ok)" in text
    assert "embedding-jerk[smoothing=0.5]" in text  # a swept label prints whole, not eaten as rich markup
    board = (tmp_path / "fresh" / "leaderboards" / "jerk" / "index.html").read_text()
    assert "failbench-example" in board and "Embedding jerk: AUC against its smoothing" in board
    assert "embedding-jerk[smoothing=0.5]" in board and "var" in board and "fail-detect" in board
    assert "threshold" in text and "streamed scores equal the offline scores" in text


def _plugin_walkthrough(demo: Path, folder: Path) -> subprocess.CompletedProcess:
    """The README's plugin walkthrough, word for word, in a fresh folder holding the quickstart's store
    (``runs/demo``), the example package and ``scripts/``. There ``.venv/bin`` runs this interpreter, and its
    pip installs into the folder (``--target``), so the project's virtualenv is left untouched."""
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- plugin-walkthrough -->\n```bash\n")[1].split("```\n<!-- /plugin-walkthrough -->")[0]
    shutil.copytree(ROOT / "tests" / "plugin_dists" / "example", folder / "failbench-example",
                    ignore=shutil.ignore_patterns("build", "*.egg-info"))
    (folder / "runs").mkdir()
    (folder / "runs" / "demo").symlink_to(demo)
    (folder / "scripts").symlink_to(ROOT / "scripts")
    site, bin_dir = folder / "site", folder / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    shims = {"pip": f'[ "$1" = install ] && shift; exec {sys.executable} -m pip install --quiet --no-deps '
                    f'--no-build-isolation --no-index --disable-pip-version-check --target {site} "$@"',
             "failbench": f'exec {FAILBENCH} "$@"', "python": f'exec {sys.executable} "$@"'}
    for name, body in shims.items():
        (bin_dir / name).write_text(f"#!/usr/bin/env bash\n{body}\n")
        (bin_dir / name).chmod(0o755)
    path = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))
    return subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=folder, capture_output=True, text=True,
                          timeout=1200, env=dict(os.environ, PYTHONPATH=path, COLUMNS="300"))
