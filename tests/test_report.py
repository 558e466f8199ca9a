"""Report, leaderboard and dashboard, end to end on one small run.

The store holds synthetic rollouts with labelled modes and 40 real PyBullet rollouts of the noisy scripted
expert with injected freeze, drift and drop.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from harness.cli import app
from harness.collect.collector import PolicyRef, collect
from harness.data import RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.info.metrics import TRIPLET
from harness.leaderboard import publish
from harness.leaderboard.site import SORT_SCRIPT
from harness.leaderboard.views import Section, sort_key
from harness.protocols import load_matrix, load_results, run_matrix
import harness
from harness.report import build_tables, write_report
from harness.report.dashboard import DashboardError, episode_view, write_dashboard, write_gallery
from harness.report.frame import UNPLANNED
from harness.report.terminal import MISSING
from tests.helpers import suite_script

MATRIX = """
name = "report-test"
seeds = [0, 1]
alphas = [0.2, 0.3]

[stores]
main = "store"

[[protocols]]
name = "id-a"
kind = "in-domain"
store = "main"
source = { policy = "a", domain = "sim/maniskill" }

[[protocols]]
name = "ms-to-pb"
kind = "sim-to-real"
store = "main"
source = { policy = "a", domain = "sim/maniskill" }
target = { domain = "sim/pybullet", policy = "a" }

[[protocols]]
name = "pybullet-scripted"
kind = "in-domain"
store = "main"
source = { policy = "scripted(noise=0.1)" }

[[detectors]]
id = "tri-info"
params = { projection = "pca", k = 3, hidden_size = 8, epochs = 3 }
sweep = { window = [10, 20] }

[[detectors]]
id = "tri-info"
label = "gru[h_a]"
params = { projection = "pca", k = 3, window = 10, hidden_size = 8, epochs = 3, metrics = ["h_a"] }

[[detectors]]
id = "logreg"
label = "logreg[h_a]"
params = { projection = "pca", k = 3, window = 10, metrics = ["h_a"] }

[[detectors]]
id = "stac"
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    store = RolloutStore(root / "store", create=True)
    common = {"length": (40, 50), "state_emb_dim": 12, "action_emb_dim": 8, "env": "sim:pick"}
    store.extend(make_synthetic_rollouts(40, seed=0, policy="a", domain="sim/maniskill", id_prefix="a", **common))
    store.extend(make_synthetic_rollouts(24, seed=1, policy="a", domain="sim/pybullet", id_prefix="p", **common))
    collect("pybullet:pick_cube", PolicyRef("scripted", options=(("noise", 0.1),)), store, episodes=10,
            inject=("none", "freeze", "drift:magnitude=0.3", "drop"), workers=2)
    (root / "matrix.toml").write_text(MATRIX)
    run_matrix(load_matrix(root / "matrix.toml"), root / "run")
    return root / "run"


def test_report_writes_every_table_and_figure(run, tmp_path):
    report = write_report(run, tmp_path / "report")
    index = json.loads((tmp_path / "report" / "index.json").read_text())
    for name in index["files"]["csv"] + index["files"]["png"]:
        assert (tmp_path / "report" / name).stat().st_size > 0, name
    for name in index["files"]["png"]:
        assert (tmp_path / "report" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"ba_id-a.png", "ba_ms-to-pb-sim-to-sim-cross-simulator.png", "sensitivity_window.png",
            "correlation_main.png", "traces_main.png", "confusion_tri-info-window-10.png"} <= set(index["files"]["png"])

    results = [r for r in load_results(run) if r.ok]
    auc = report.tables["auc"].set_index(["detector", "protocol_label"])
    expected = pd.DataFrame([{"detector": r.detector, "protocol_label": r.protocol_label,
                              "auc": r.metrics["0.2"]["auc"]} for r in results])
    for (detector, protocol), group in expected.groupby(["detector", "protocol_label"]):
        assert auc.loc[(detector, protocol), "auc_mean"] == pytest.approx(group["auc"].mean())
        assert auc.loc[(detector, protocol), "n"] == 2
    # stac does not apply to the scripted expert (it samples no chunks), and its successes end at success,
    # before tri-info at W = 20 can speak (its first scored step is t = 19)
    assert len(auc) == 5 * 3 - 2
    status = report.tables["status"]
    na = status[status["status"] == "n/a"].set_index(["protocol", "detector"])
    assert set(na.index) == {("pybullet-scripted", "stac"), ("pybullet-scripted", "tri-info[window=20]")}
    assert na.loc[("pybullet-scripted", "stac"), "reason"].str.contains("sampled_chunks").all()
    assert na.loc[("pybullet-scripted", "tri-info[window=20]"), "reason"].str.contains("have no scored step").all()

    window = report.tables["sensitivity_window"]
    assert set(window["window"]) == {10, 20} and set(window["detector_id"]) == {"tri-info"}
    assert set(window["metrics"]) == {",".join(TRIPLET)}  # gru[h_a] at W=10 is not averaged into the triplet's line
    assert report.tables["sensitivity_k"].empty  # k was not swept: no empty CSV, named in the index instead
    assert "sensitivity_k" in index["files"]["empty"] and not (tmp_path / "report" / "sensitivity_k.csv").exists()
    assert "sensitivity_window.csv" in index["files"]["csv"]
    plugins = report.tables["plugins"].set_index("detector")
    assert set(plugins.index) == set(status["detector"]) and set(plugins["distribution"]) == {"failbench"}
    assert plugins.loc["stac", "code"] != plugins.loc["tri-info[window=10]", "code"]  # each built-in its own module
    layout = report.tables["logreg_vs_gru"]
    assert set(zip(layout["model"], layout["setting"])) == {("LogReg", "ID"), ("LogReg", "OOD"), ("GRU", "ID"),
                                                             ("GRU", "OOD")}
    assert set(report.tables["ablation"]["group"]) == {"triplet", "single"}
    alpha = report.tables["alpha"]
    assert set(alpha["rule"]) == {"fcp", "fcp-pointwise", "native"} and set(alpha.loc[alpha["rule"] == "native", "detector"]) == {"stac"}
    assert set(report.tables["ba_curves"]["progress"]) == {round(p / 10, 1) for p in range(1, 11)}

    compute = report.tables["compute"].set_index("detector_id")  # a row per id, its labels summed
    ok = [r for r in results if r.ok]
    assert set(compute.index) == {r.detector_id for r in ok} and compute["share"].sum() == pytest.approx(1)
    tri_info = [r for r in ok if r.detector_id == "tri-info"]
    assert compute.loc["tri-info", "cells"] == len(tri_info)
    assert compute.loc["tri-info", "cell_s"] == pytest.approx(sum(r.timings["cell_s"] for r in tri_info))
    assert all(r.timings["cell_s"] >= r.timings["fit_s"] + r.timings["score_s"] for r in ok)
    assert compute["cell_s"].is_monotonic_decreasing and compute["share"].dtype == float
    latency = report.tables["latency"].set_index("detector")  # a row per label: each swept W its own
    assert {"tri-info[window=10]", "tri-info[window=20]", "stac"} <= set(latency.index)
    assert (latency.loc[["tri-info[window=10]", "stac"], "monitor_us_median"] > 0).all()
    assert list(report.sections) == ["tri-info-studies"]  # the Tri-Info plugin's section, through the hook

    accuracy = report.tables["attribution_accuracy"].set_index("detector")
    assert set(accuracy.index) == {"tri-info[window=10]", "tri-info[window=20]"}  # the single-signal GRU cannot name
    confusion = report.tables["attribution_confusion"]
    assert set(confusion["failure_mode"]) <= {"freeze", "drift", "phantom_grasp", "drop"}
    nameable = confusion[confusion["failure_mode"] != "drop"]
    assert nameable.groupby("detector")["count"].sum().to_dict() == accuracy["n"].to_dict()
    lead = report.tables["lead_time"]
    assert set(lead["detector"]) == {r.detector for r in results} and (lead["detected"].between(0, 1)).all()
    correlation = pd.read_csv(tmp_path / "report" / "correlation_main.csv", index_col=0)
    assert correlation.shape == (8, 8) and np.allclose(np.diag(correlation.to_numpy()), 1.0)


def _chromium(page, screenshot):
    binary = shutil.which("chromium")
    assert binary, "Debian's chromium is missing; scripts/setup.sh installs it"
    common = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
              "--window-size=1280,1600"]
    dom = subprocess.run([*common, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    subprocess.run([*common, f"--screenshot={screenshot}", page.as_uri()], capture_output=True, timeout=120,
                   check=True)
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line]
    return dom.stdout, console


def test_cells_a_narrower_matrix_no_longer_plans_are_listed_and_read_by_no_table(run, tmp_path):
    """A run folder rerun with a detector taken out of its matrix keeps that detector's cells (they cost
    compute); its report and board read none of them, and list each one as not in the matrix."""
    assert MATRIX.endswith('[[detectors]]\nid = "stac"\n')
    narrowed = tmp_path / "run"
    shutil.copytree(run, narrowed)
    (tmp_path / "narrow.toml").write_text(MATRIX.removesuffix('[[detectors]]\nid = "stac"\n')
                                          .replace('main = "store"', f'main = "{run.parent / "store"}"'))
    run_matrix(load_matrix(tmp_path / "narrow.toml"), narrowed)
    stac_cells = [r for r in load_results(narrowed) if r.detector == "stac"]
    assert len(stac_cells) == 3 * 2  # kept in the folder: 3 protocols x 2 seeds

    full, narrow = build_tables(run, read_stores=False), build_tables(narrowed, read_stores=False)
    for name in ("auc", "alpha", "calibration", "ranking", "latency"):
        assert "stac" not in set(narrow.tables[name].reset_index()["detector"]), name
    kept = full.tables["auc"][full.tables["auc"]["detector"] != "stac"].reset_index(drop=True)
    pd.testing.assert_frame_equal(narrow.tables["auc"].reset_index(drop=True), kept)

    status = narrow.tables["status"]
    listed = status[status["status"] == UNPLANNED]
    assert set(listed["detector"]) == {"stac"}
    assert sorted(reason.split()[1] for reason in listed["reason"]) == sorted(cell.cell for cell in stac_cells)

    board = tmp_path / "board"
    publish(narrowed, board, store_figures=False)
    assert not (board / "detectors" / "stac.html").exists() and (board / "detectors" / "gru-h_a.html").exists()
    assert UNPLANNED in (board / "README.md").read_text()


def test_publish_writes_a_leaderboard_that_chromium_renders(run, tmp_path):
    out = tmp_path / "leaderboards" / "tiny"
    notes = tmp_path / "notes.md"
    notes.write_text("How this was made:\n\n| step | command |\n|---|---|\n| run | `failbench run m.toml` |\n")
    (out / "detectors").mkdir(parents=True)
    (out / "detectors" / "retired.html").write_text("an earlier publish's page")  # this run has no such detector
    (out / "dashboards").mkdir()
    (out / "dashboards" / "gallery.html").write_text("drawn by failbench dashboard")
    published = publish(run, out, name="tiny", notes=notes)
    assert not (out / "detectors" / "retired.html").exists()
    assert (out / "dashboards" / "gallery.html").read_text() == "drawn by failbench dashboard"
    assert [p.name for p in out.parent.iterdir()] == ["tiny"]  # no staging folder left beside it
    board = json.loads((out / "leaderboard.json").read_text())
    assert board["name"] == "tiny" and board["version"] and len(board["config_hash"]) == 12 and board["date"]
    assert len(board["tables"]["auc"]) == 13  # as in the report: stac and tri-info W = 20 n/a on pybullet-scripted
    auc = pd.DataFrame(board["tables"]["auc"])
    best_other = pd.DataFrame(board["tables"]["best_other"])
    for protocol, rows in auc[auc["reference"].isna()].groupby("protocol_label"):
        compared = best_other[best_other["protocol_label"] == protocol].set_index("detector")
        assert sorted(compared.index) == sorted(rows["detector"])  # every ranked detector, once
        means = rows.set_index("detector")["auc_mean"]
        for detector, row in compared.iterrows():
            assert row["best_other"] != detector and means[row["best_other"]] == means.drop(detector).max()
            assert row["gap_low"] <= row["gap"] <= row["gap_high"]
            assert row["gap"] == pytest.approx(row["auc"] - row["other_auc"], abs=1e-9)
            expected = "above" if row["gap_low"] > 0 else "below" if row["gap_high"] < 0 else "indistinguishable"
            assert row["verdict"] == expected
    markdown = (out / "README.md").read_text()
    assert "## AUC (mean ± std over seeds [95% interval])" in markdown and "tri-info[window=10]" in markdown
    assert markdown.index("## Ranking per protocol kind") < markdown.index("## AUC")  # the ranked table first
    ranking = pd.DataFrame(board["tables"]["ranking"])
    for kind, rows in ranking.groupby("kind"):
        ranked = rows.dropna(subset=["rank"])
        assert ranked["rank"].tolist() == sorted(ranked["rank"]) and ranked["auc"].is_monotonic_decreasing
    assert (auc["auc_low"] <= auc["auc_mean"] + 1e-12).all() and (auc["auc_mean"] <= auc["auc_high"] + 1e-12).all()
    assert "α = 0.2" in markdown and "native rule" in markdown and "Cells not scored" in markdown
    assert "## Paired test: each detector against the best other detector (AUC)" in markdown
    assert markdown.index("## Figures") < markdown.index("## Notes") < markdown.index("How this was made")  # last
    for study in ("## Tri-Info metric sets", "## One metric: GRU against logistic regression",
                  "## Sensitivity to the window W"):
        assert study in markdown
    assert "## Sensitivity to k" not in markdown  # k was not swept
    assert pd.read_csv(out / "leaderboard.csv").shape[0] == 13
    names = {p.relative_to(out).as_posix() for p in published.pages}
    assert {"index.html", "detectors/stac.html", "protocols/id-a.html"} <= names and len(names) == 1 + 5 + 3
    stac_page = (out / "detectors" / "stac.html").read_text()
    assert "Plugin" in stac_page and "plugins.detectors" not in stac_page  # the package and version, not the path
    assert "STAC: cumulative MMD between overlapping sampled chunks" in stac_page  # the plugin's own summary
    assert "AUC by failure mode" not in markdown  # on the protocol and detector pages only
    modes = pd.DataFrame(board["tables"]["auc_by_mode"])
    assert "drift" in set(modes["failure_mode"]) and (modes["failures"] > 0).all()  # every failure injected here
    assert (modes.groupby(["protocol_label", "detector"])["successes"].nunique() == 1).all()
    protocol_page = (out / "protocols" / "id-a.html").read_text()
    assert "AUC by failure mode" in protocol_page and "drift" in protocol_page
    assert "## Compute: where the run's time went" in markdown and "Compute:" not in stac_page
    cost = stac_page[stac_page.index("Cost per step"):stac_page.index("First scored step")]
    assert "stac" in cost and "tri-info" not in cost  # only its own cost rows
    assert f"<code>failbench</code> {harness.__version__}" in (out / "index.html").read_text()

    for page in published.pages:
        text = page.read_text()
        assert "http://" not in text and "https://" not in text and "<script src" not in text
        assert text.count("<script>") == 1  # the column sorter, inline
        for source in [part.split("'")[0] for part in text.split("src='")[1:]]:
            assert (page.parent / source).resolve().exists(), (page, source)
    dom, console = _chromium(out / "index.html", tmp_path / "index.png")
    assert console == []
    assert len(re.findall(r'<table[^>]*class="[^"]*\bboard\b', dom)) >= 4 and "tri-info[window=20]" in dom
    assert "<code>failbench run m.toml</code>" in dom and "GRU against logistic regression" in dom
    assert (tmp_path / "index.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    dom, console = _chromium(out / "protocols" / "ms-to-pb-sim-to-sim-cross-simulator.html", tmp_path / "p.png")
    assert console == [] and "sim-to-sim, cross-simulator" in dom


def test_leaderboard_columns_sort_in_the_page_without_a_server(tmp_path):
    """A click on a header sorts its table in the browser: numbers as numbers (also inside "mean ± std" and
    interval texts), texts alphabetically, missing values last; a second click reverses."""
    table = pd.DataFrame({"detector": ["b", "a", "c", "d"], "auc": ["0.9 ± 0.1", "10.5", MISSING, "2 [1, 3]"],
                          "gap": [-0.5, 0.25, 1e-3, np.nan]})
    section = Section("t", table)
    assert [sort_key(v) for v in table["auc"]] == ["0.9", "10.5", "", "2.0"]
    clicks = {"auc once": ("th:nth-child(2)", 1), "auc twice": ("th:nth-child(2)", 2), "gap": ("th:nth-child(3)", 1),
              "detector twice": ("th:nth-child(1)", 2)}
    orders = {}
    for name, (header, times) in clicks.items():
        page = tmp_path / f"{name.replace(' ', '-')}.html"
        page.write_text(f"<!doctype html><html><body>{section.html()}{SORT_SCRIPT}<script>"
                        f"for (var i = 0; i < {times}; i++) document.querySelector('table.board {header}').click();"
                        f"</script></body></html>")
        dom, console = _chromium(page, tmp_path / f"{page.stem}.png")
        assert console == []
        orders[name] = re.findall(r"<tr><td[^>]*>(\w)</td>", dom)
    assert orders == {"auc once": ["a", "d", "b", "c"], "auc twice": ["b", "d", "a", "c"],
                      "gap": ["a", "c", "b", "d"], "detector twice": ["a", "b", "c", "d"]}


def test_dashboard_and_gallery(run, tmp_path):
    results = {r.detector: r for r in load_results(run) if r.ok and r.protocol == "id-a" and r.seed == 0}
    cell = results["tri-info[window=10]"]
    rows = pd.read_parquet(run / "cells" / cell.cell / "scores.parquet")
    failed = rows[(rows["label"] == 1) & rows["failure_mode"].notna()].iloc[0]
    view = episode_view(run, failed["episode_id"], detector="tri-info[window=10]", protocol="id-a", seed=0)
    assert view.signal_names == ["h_a", "i_a_a1", "i_ss1_a"] and view.signals.shape == (failed["length"], 3)
    assert view.alarm_step == (None if pd.isna(failed["alarm_step"]) else failed["alarm_step"])
    assert view.failure_mode == failed["failure_mode"] and view.diagnosed_mode == failed["diagnosed_mode"]
    assert np.isfinite(view.threshold[:failed["scored_length"]]).all()
    assert view.title().splitlines()[0] == f"{failed['episode_id']} (failure)"
    assert f"injected {failed['failure_mode']} @ " in view.title()
    assert "injected" not in dataclasses.replace(view, failure_mode="none", failure_onset=None).title()
    png, page = write_dashboard(view, tmp_path / "dash")
    assert png.read_bytes()[:4] == b"\x89PNG" and png.name in page.read_text()

    png, page = write_gallery(run, tmp_path / "dash", count=4, detector="tri-info[window=10]", protocol="id-a",
                              seed=0)
    facts = json.loads((tmp_path / "dash" / "gallery.json").read_text())
    assert len(facts) == 4 and sum(f["outcome"] == "failure" for f in facts) == 2
    with pytest.raises(DashboardError, match="not a test episode"):
        episode_view(run, "no-such-episode", detector="tri-info[window=10]", protocol="id-a", seed=0)
    with pytest.raises(DashboardError, match="not calibrated"):
        episode_view(run, None, detector="stac", protocol="id-a", seed=0, alpha=0.5)


def _as_another_suite(board: Path, suffix: str) -> None:
    """Rename a published board's protocols (labels, pooled scores, BA figures) as another suite's would be."""
    from harness.report import POOLED_FILE, slug

    saved = json.loads((board / "leaderboard.json").read_text())
    labels = sorted({row["protocol_label"] for row in saved["tables"]["auc"]}, key=len, reverse=True)
    text = (board / "leaderboard.json").read_text()
    for label in labels:
        text = text.replace(f'"{label}"', f'"{label}{suffix}"')
    (board / "leaderboard.json").write_text(text)
    pooled = pd.read_parquet(board / "report" / POOLED_FILE)
    pooled["protocol_label"] = pooled["protocol_label"] + suffix
    pooled.to_parquet(board / "report" / POOLED_FILE, index=False)
    for label in labels:
        (board / "report" / f"ba_{slug(label)}.png").rename(board / "report" / f"ba_{slug(label + suffix)}.png")


def _without_auc_column(board: Path, column: str) -> None:
    saved = json.loads((board / "leaderboard.json").read_text())
    saved["columns"]["auc"].remove(column)
    for row in saved["tables"]["auc"]:
        del row[column]
    (board / "leaderboard.json").write_text(json.dumps(saved))


def test_published_suites_merge_into_one_board_ranked_over_all_of_them(run, tmp_path):
    from harness.leaderboard import merge
    from harness.leaderboard.boards import BoardError
    from harness.report import POOLED_FILE
    from harness.report.tables import ranking_table

    first, second = tmp_path / "suite-a", tmp_path / "suite-b"
    publish(run, first, name="suite-a", store_figures=False)
    publish(run, second, name="suite-b", store_figures=False)
    with pytest.raises(BoardError, match="is in both"):  # the same protocols twice
        merge([first, second], tmp_path / "clash")
    _as_another_suite(second, " (b)")
    _without_auc_column(second, "tied_pairs")  # as a board published before the AUC table had it
    runner = CliRunner()
    result = runner.invoke(app, ["publish", str(first), str(second), "--out", str(tmp_path / "v2")])
    assert result.exit_code == 0, result.output
    assert "2 boards merged" in result.output
    merged = tmp_path / "v2"
    board = json.loads((merged / "leaderboard.json").read_text())
    assert [suite["name"] for suite in board["suites"]] == ["suite-a", "suite-b"]
    assert set(board["stores"]) == {f"suite-{x}/{store}" for x in "ab" for store in json.loads(
        (first / "leaderboard.json").read_text())["stores"]}
    one = json.loads((first / "leaderboard.json").read_text())
    for table in ("auc", "floor", "best_other", "alpha", "calibration"):  # per protocol: the boards side by side
        assert len(board["tables"][table]) == 2 * len(one["tables"][table])
    pooled = pd.concat([pd.read_parquet(b / "report" / POOLED_FILE) for b in (first, second)], ignore_index=True)
    expected = ranking_table(pooled)
    ranking = pd.DataFrame(board["tables"]["ranking"])
    assert ranking["detector"].tolist() == expected["detector"].tolist()
    np.testing.assert_allclose(ranking["auc"], expected["auc"])
    alone = pd.DataFrame(one["tables"]["ranking"]).set_index(["kind", "detector"])
    for row in ranking.itertuples():  # every kind now spans both suites' protocols
        assert row.protocols == 2 * alone.loc[(row.kind, row.detector), "protocols"]
        assert row.auc_low <= row.auc <= row.auc_high
    markdown = (merged / "README.md").read_text()
    assert markdown.index("## Ranking per protocol kind") < markdown.index("## AUC")
    assert "## Tri-Info metric sets" in markdown  # the plugin section, over both boards
    figures = {p.name for p in (merged / "report").glob("*.png")}
    assert {"ba_id-a.png", "ba_id-a-b.png"} <= figures
    assert any(name.endswith(".suite-a.png") for name in figures)  # a name both boards drew, kept twice
    assert (merged / "protocols" / "id-a-b.html").is_file() and (merged / "index.html").is_file()
    result = runner.invoke(app, ["publish", str(first), str(run), "--out", str(tmp_path / "mixed")])
    assert result.exit_code == 2 and "not published boards" in result.output and str(run) in result.output
    tied = pd.DataFrame(board["tables"]["auc"]).set_index(["detector", "protocol_label"])["tied_pairs"]
    for (detector, protocol), share in tied.items():  # suite-b's board had no column: its pooled scores give it
        assert share == pytest.approx(tied[(detector, protocol.removesuffix(" (b)"))], nan_ok=True)
    assert tied.notna().any() and "tied_pairs" in one["columns"]["auc"]
    (first / "report" / POOLED_FILE).unlink()  # as a board published before boards kept their pooled scores
    with pytest.raises(BoardError, match="published by an older failbench"):
        merge([first, second], tmp_path / "old")


def test_cli_report_publish_and_dashboard(run, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["report", str(run), "--out", str(tmp_path / "r"), "--no-store-figures"])
    assert result.exit_code == 0, result.output
    assert "AUC (max-pooled), mean over seeds" in result.output and "no rows, not written: " in result.output
    auc = write_report(run, tmp_path / "again", store_figures=False).tables["auc"]
    first = auc.iloc[0]
    assert f"{first['auc_mean']:.3f}" in result.output  # the numbers, not only file counts
    assert (tmp_path / "r" / "auc.csv").exists() and not (tmp_path / "r" / "correlation_main.csv").exists()
    result = runner.invoke(app, ["dashboard", str(run), "--gallery", "2", "--out", str(tmp_path / "d")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "d" / "gallery.png").exists()
    result = runner.invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 2 and "no matrix.json" in result.output


def test_comparing_a_run_with_itself_gives_a_zero_gap_on_every_protocol_it_ran(run):
    """benchmarks/suites/compare_runs.py pairs each cell with the other run's of the same protocol and seed, of
    the same detector or of another one named for the "before" run."""
    table = suite_script("compare_runs").compare(str(run), str(run), "stac")
    ran = {r.protocol_label for r in load_results(run) if r.ok and r.detector == "stac"}
    assert set(table.index) == ran and len(ran) >= 2
    assert (table["auc_before"] == table["auc_after"]).all() and (table["gap"] == 0).all()
    assert (table["verdict"] == "indistinguishable").all() and (table["n"] == 2).all()
    assert (table["fit_s before"] == table["fit_s after"]).all() and (table["fit_s after"] >= 0).all()
    with pytest.raises(SystemExit, match="no finished cell of detector 'nothing'"):
        suite_script("compare_runs").compare(str(run), str(run), "nothing")
    against = suite_script("compare_runs").compare(str(run), str(run), "stac", "logreg[h_a]")
    logreg = {r.protocol_label for r in load_results(run) if r.ok and r.detector == "logreg[h_a]"}
    assert set(against.index) == ran & logreg and len(against) >= 1
    assert (against["auc_after"] == table.loc[against.index, "auc_after"]).all()
    assert (against["auc_before"] != against["auc_after"]).any()


def test_comparing_two_reports_lines_up_auc_and_tnr_per_detector_and_protocol(run, tmp_path):
    """benchmarks/suites/compare_reports.py reads two report folders; a report against itself shows the same
    AUC and TNR before and after, and a detector the reports do not hold is named."""
    write_report(run, tmp_path / "r", store_figures=False)
    compare = suite_script("compare_reports").compare
    alphas = tuple(sorted(set(pd.read_csv(tmp_path / "r" / "alpha.csv")["alpha"])))
    table = compare(tmp_path / "r", tmp_path / "r", ["stac", "tri-info[window=10]"], alphas)
    auc = pd.read_csv(tmp_path / "r" / "auc.csv").set_index(["detector", "protocol_label"])
    assert list(dict.fromkeys(table["detector"])) == ["stac", "tri-info[window=10]"]
    for row in table.itertuples():
        assert row.auc_before == row.auc_after == auc.loc[(row.detector, row.protocol_label), "auc_mean"]
    for alpha in alphas:
        assert (table[f"tnr{alpha:g}_before"] == table[f"tnr{alpha:g}_after"]).all()
        assert table[f"tnr{alpha:g}_after"].between(0, 1).all()
    with pytest.raises(SystemExit, match="not in both reports: \\['nothing'\\]"):
        compare(tmp_path / "r", tmp_path / "r", ["nothing"])
    with pytest.raises(SystemExit, match="no auc.csv"):
        compare(tmp_path, tmp_path / "r")


def test_findings_pairs_each_swept_window_and_k_with_the_default_at_the_other_held():
    """A k sweep at the default W pairs each k with the triplet at the most common k (5) and the same W; the W
    sweep pairs only with the default W at the same k; a single-metric GRU is in neither."""
    findings = suite_script("findings")
    triplet = ",".join(TRIPLET)
    cells = pd.DataFrame([
        {"detector": "tri-info[window=10]", "model": "GRU", "metrics": triplet, "window": 10, "k": 5},
        {"detector": "tri-info[window=30]", "model": "GRU", "metrics": triplet, "window": 30, "k": 5},
        {"detector": "tri-info[k=10]", "model": "GRU", "metrics": triplet, "window": 30, "k": 10},
        {"detector": "tri-info[k=3]", "model": "GRU", "metrics": triplet, "window": 30, "k": 3},
        {"detector": "gru h_a", "model": "GRU", "metrics": "h_a", "window": 30, "k": 5},
    ])
    pairs = findings.comparison_pairs(cells)
    assert pairs["W against the default W"] == [("tri-info[window=10]", "tri-info[window=30]")]
    assert pairs["k against the default k"] == [("tri-info[k=3]", "tri-info[window=30]"),
                                                ("tri-info[k=10]", "tri-info[window=30]")]


def test_findings_pairs_each_ablation_comparison_and_prints_its_paired_gaps(run, capsys):
    """benchmarks/suites/findings.py reads the comparisons' pairs from the cells' parameters (the h_a GRU with
    the h_a LogReg; the triplet at W = 20 against the most common W, 10) and prints each with its interval."""
    from harness.rundir import read_results

    findings = suite_script("findings")
    results = read_results(run)
    pairs = findings.comparison_pairs(findings.signal_cells(findings.cells_frame(results)))
    assert pairs == {"GRU against LogReg": [("gru[h_a]", "logreg[h_a]")], "triplet against all eight": [],
                     "W against the default W": [("tri-info[window=20]", "tri-info[window=10]")],
                     "k against the default k": []}
    findings.main(str(run))
    printed = capsys.readouterr().out
    paired = printed.split("### Paired: GRU against LogReg, max-pooled")[1].split("###")[0]
    gru_ran, logreg_ran = ({r.protocol_label for r in results if r.ok and r.detector == label}
                           for label in pairs["GRU against LogReg"][0])
    assert gru_ran & logreg_ran and paired.count("logreg[h_a]") == len(gru_ran & logreg_ran)
    assert re.search(r"indistinguishable|above|below", paired)
    assert "### Paired: triplet against all eight\n\n(not in this run)" in printed


def test_findings_ranks_the_default_detectors_and_lists_the_references_after_them_unranked():
    """findings.py's table by protocol kind: variants (a label other than the id) are left out, the ranked
    detectors come first by their OOD mean, and the ceiling and the floor follow, named by role, with no rank."""
    rows = [("strong", None, "id", False, 0.8), ("strong", None, "ct", True, 0.6), ("weak", None, "ct", True, 0.5),
            ("oracle", "ceiling", "id", False, 0.9), ("oracle", "ceiling", "ct", True, 0.7),
            ("chance", "floor", "ct", True, 0.52)]
    cells = pd.DataFrame([{"rule": "fcp", "cell": f"c{i}", "detector": d, "detector_id": d, "reference": r,
                           "kind": k, "ood": o, "auc": a} for i, (d, r, k, o, a) in enumerate(rows)]
                         + [{"rule": "fcp", "cell": "v", "detector": "strong + x", "detector_id": "strong",
                             "reference": None, "kind": "ct", "ood": True, "auc": 0.99}])
    table = suite_script("findings").detectors_by_protocol_kind(cells)
    assert list(table.index) == ["strong", "weak", "oracle (ceiling)", "chance (floor)"]
    assert table["OOD rank"].tolist()[:2] == [1, 2] and table["OOD rank"].iloc[2:].isna().all()
    assert table.loc["oracle (ceiling)", "OOD"] == 0.7 and table.loc["strong", "id"] == 0.8


def test_a_run_without_tri_info_gets_none_of_its_tables_or_figures(run, tmp_path):
    """Tri-Info's section applies only when one of its detectors ran: a run of stac alone writes none of it."""
    stac_only = tmp_path / "stac-run"
    shutil.copytree(run, stac_only, ignore=lambda folder, names: [
        name for name in names if (run / "cells" / name / "result.json").exists()
        and json.loads((run / "cells" / name / "result.json").read_text())["detector_id"] != "stac"])
    report = write_report(stac_only, tmp_path / "report")
    written = set(report.files["csv"]) | set(report.files["png"]) | set(report.files["empty"])
    assert report.sections == {} and "auc.csv" in written and "latency.csv" in written
    assert not {name for name in written if name.startswith(("sensitivity", "ablation", "logreg_vs_gru",
                                                              "correlation", "traces"))}


def test_a_report_section_that_fails_or_reuses_a_name_is_named(run, monkeypatch, tmp_path):
    from harness.report import ReportSectionError, build_tables
    from harness.report.sections import ReportSection, ReportTable

    class Failing(ReportSection):
        detectors = ("stac",)

        def tables(self, run):
            raise KeyError("window")

    class Clashing(Failing):
        def tables(self, run):
            return [ReportTable("auc", "AUC again", pd.DataFrame({"x": [1]}))]

    for section, message in ((Failing, r"report section 'mine' \(Failing\) failed on .*: KeyError: 'window'"),
                             (Clashing, r"report section 'mine': table name 'auc' is already taken")):
        monkeypatch.setattr("harness.registry._default", None)
        harness.register("report_sections", "mine", section)
        with pytest.raises(ReportSectionError, match=message):
            build_tables(run)
    result = CliRunner().invoke(app, ["report", str(run), "--out", str(tmp_path / "r")], env={"COLUMNS": "300"})
    assert result.exit_code == 2 and "table name 'auc' is already taken" in result.output  # named, no traceback


def test_sensitivity_holds_the_other_parameter_at_its_default():
    """A W sweep at k = 5 and a k sweep at W = 30 share the default cell; neither line mixes in the other sweep."""
    from plugins.detectors.report import sensitivity_table

    triplet = ",".join(TRIPLET)
    grid = [(30, 5, 0.70), (10, 5, 0.60), (20, 5, 0.65), (30, 3, 0.50), (30, 8, 0.90)]
    cells = pd.DataFrame([{"cell": f"c{i}-{seed}", "rule": "fcp", "detector_id": "tri-info", "metrics": triplet,
                           "protocol_label": "id", "window": w, "k": k, "auc": auc + seed / 100}
                          for i, (w, k, auc) in enumerate(grid) for seed in (0, 1)])
    window = sensitivity_table(cells, "window").set_index("window")["auc_mean"]
    assert window.to_dict() == pytest.approx({10: 0.605, 20: 0.655, 30: 0.705})
    k = sensitivity_table(cells, "k").set_index("k")["auc_mean"]
    assert k.to_dict() == pytest.approx({3: 0.505, 5: 0.705, 8: 0.905})


def test_ablation_rows_use_the_default_window_and_k_on_shared_protocols():
    from plugins.detectors.report import ablation_table

    triplet = ",".join(TRIPLET)
    rows = [(triplet, 30, 5, 0.70), (triplet, 30, 5, 0.72), (triplet, 10, 5, 0.30), (triplet, 30, 8, 0.90),
            ("h_a", 30, 5, 0.55), (triplet, 30, 5, 0.10, "triplet-only protocol")]
    cells = pd.DataFrame([{"cell": f"c{i}", "rule": "fcp", "detector_id": "tri-info", "metrics": metrics, "ood": False,
                           "protocol_label": protocol[0] if protocol else "id", "window": w, "k": k, "auc": auc}
                          for i, (metrics, w, k, auc, *protocol) in enumerate(rows)])
    table = ablation_table(cells).set_index("group")
    assert table.loc["triplet", "auc_mean"] == pytest.approx(0.71) and table.loc["triplet", "n"] == 2
    assert table.loc["single", "auc_mean"] == pytest.approx(0.55)


def test_the_ba_axis_holds_every_curve_and_band():
    from harness.report.figures import ba_limits

    usual = pd.DataFrame({"ba_mean": [0.5, 0.9], "ba_std": [0.05, np.nan]})
    assert ba_limits(usual) == (0.3, 1.02)
    low = pd.DataFrame({"ba_mean": [0.12, 0.8], "ba_std": [0.05, 0.3]})  # a curve near 0.1, a band above 1
    bottom, top = ba_limits(low)
    assert bottom <= 0.07 and bottom >= 0.0 and top >= 1.1


REFERENCE_MATRIX = """
name = "references"
seeds = [0, 1]
alphas = [0.3]
stores = { main = "store" }
protocols = [{ name = "id", kind = "in-domain", store = "main" }]
[[detectors]]
id = "var"
params = { window = 10, hidden_size = 8, epochs = 3 }
[[detectors]]
id = "oracle"
params = { hidden_size = 16, epochs = 5 }
[[detectors]]
id = "chance"
"""


def test_every_detector_is_measured_against_the_ceiling_and_the_floor(tmp_path):
    """oracle and chance frame var: the share of their gap var closes (from the means over seeds); both are
    listed after the detectors a board ranks and get no share of their own."""
    from harness.leaderboard.views import build_views
    from harness.report import build_tables

    from tests.baseline_cases import make_case

    # failures show in the privileged state only, which the oracle reads and var does not
    RolloutStore(tmp_path / "store", create=True).extend(make_case(("privileged",), n=80))
    (tmp_path / "matrix.toml").write_text(REFERENCE_MATRIX)
    run_matrix(load_matrix(tmp_path / "matrix.toml"), tmp_path / "run")
    results = {(r.detector, r.seed): r for r in load_results(tmp_path / "run")}
    assert results[("oracle", 0)].reference == "ceiling" and results[("chance", 1)].reference == "floor"
    assert results[("var", 0)].reference is None
    auc = {key: result.metrics["0.3"]["auc"] for key, result in results.items()}
    assert all(auc[("oracle", s)] >= 0.9 > auc[("chance", s)] for s in (0, 1))  # a ceiling above the floor
    mean = {detector: np.mean([auc[(detector, s)] for s in (0, 1)]) for detector in ("var", "oracle", "chance")}
    report = build_tables(tmp_path / "run", read_stores=False)
    (row,) = report.tables["headroom"].itertuples()
    assert row.detector == "var" and row.n == 2 and not row.above_ceiling
    assert row.closed == pytest.approx((mean["var"] - mean["chance"]) / (mean["oracle"] - mean["chance"]))
    assert row.ceiling_auc == pytest.approx((auc[("oracle", 0)] + auc[("oracle", 1)]) / 2)
    views = build_views(report, {})
    assert list(views.auc().index) == ["var", *sorted(["oracle", "chance"], key=lambda d: -np.mean(
        [auc[(d, 0)], auc[(d, 1)]]))]
    assert list(views.headroom().index) == ["var"]


def test_an_auc_made_of_ties_is_marked_as_no_opinion_and_chance_is_not():
    """A detector that gives nearly every test rollout one score has an AUC near 0.5 with a narrow interval, as
    chance has: the share of tied failure-success pairs tells them apart, and the leaderboard marks it."""
    from harness.leaderboard.views import TIED_MARK, Views
    from harness.report import Report
    from harness.report.tables import TIED_PAIRS_MARK, with_tied_pairs

    labels = np.r_[np.ones(40), np.zeros(60)]  # 40 failures, 60 successes: 2,400 pairs
    stuck = np.where(np.arange(100) < 2, 1.0, 0.3)  # two failures stand out, 38 x 60 pairs tied
    halves = np.r_[np.repeat([0.1, 0.9], 20), np.repeat([0.1, 0.9], 30)]  # (20 x 30) x 2 tied: exactly half
    unscored = np.r_[np.full(10, np.nan), np.arange(30.0), np.full(15, np.nan), np.arange(45.0) + 0.5]
    rng = np.random.default_rng(0)
    scores = {"stuck": stuck, "halves": halves, "unscored": unscored}
    pooled = pd.concat([pd.DataFrame({"cell": f"{detector}-{seed}", "detector": detector, "protocol_label": "p",
                                      "seed": seed, "label": labels, "pooled": values,
                                      "episode_id": [f"e{i}" for i in range(100)]})
                        for seed in (0, 1)
                        for detector, values in {**scores, "chance": rng.normal(size=100)}.items()],
                       ignore_index=True)
    auc = pd.DataFrame({"detector": ["stuck", "halves", "unscored", "chance"], "protocol_label": "p",
                        "reference": None, "auc_mean": 0.5, "auc_std": 0.0, "n": 2, "auc_low": 0.45,
                        "auc_high": 0.55})
    table = with_tied_pairs(auc, pooled).set_index("detector")["tied_pairs"]
    assert table["stuck"] == pytest.approx(38 * 60 / 2400) and table["halves"] == pytest.approx(TIED_PAIRS_MARK)
    assert table["unscored"] == pytest.approx(10 * 15 / 2400)  # an unscored rollout ties only with another
    assert table["chance"] == 0.0
    assert with_tied_pairs(with_tied_pairs(auc, pooled), pooled).equals(with_tied_pairs(auc, pooled))
    shown = Views({}, Report({"auc": with_tied_pairs(auc, pooled)}, None), [], ["p"]).auc()["p"]
    assert shown["stuck"].endswith(TIED_MARK) and shown["halves"].endswith(TIED_MARK)
    assert TIED_MARK not in shown["unscored"] + shown["chance"]
    assert shown["chance"] == "0.50 ± 0.00 [0.45, 0.55]"
