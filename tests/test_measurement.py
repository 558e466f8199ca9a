"""G1's measurement rules: NaN means no opinion, calibrated alarms are checked, scaling is robust, sources are fingerprinted."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import RolloutSet
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.conformal import FunctionalCP
from harness.eval import (
    auc_max_pooled,
    auc_per_step,
    calibration_check,
    evaluate,
    first_scored_progress,
    first_scored_step,
    max_pooled,
    unscored_count,
)
from harness.info import MetricScaler
from harness.protocols.splits import Protocol
from plugins.detectors.info import TriInfoDetector
from plugins.detectors.logreg import running_summary


def _warm_successes(rng, n, warmup=10, length=50):
    """Success score curves that are NaN (unscored) for their first ``warmup`` steps, then a random walk."""
    return [np.r_[np.full(warmup, np.nan), rng.normal() + np.cumsum(rng.normal(scale=0.2, size=length - warmup))]
            for _ in range(n)]


@pytest.mark.parametrize("method", ["pointwise", "band"])
def test_unscored_steps_take_no_part_in_calibration_and_never_alarm(method):
    rng = np.random.default_rng(0)
    curves = _warm_successes(rng, 40)
    cp = FunctionalCP(alpha=0.2, method=method).fit(curves)
    assert np.isfinite(cp.threshold_).all()
    # the same curves with garbage in the unscored steps give the same threshold where they are scored
    garbage = [np.r_[np.full(10, 1e6), c[10:]] for c in curves]
    later = np.linspace(11 / 49, 1, 20)
    np.testing.assert_allclose(FunctionalCP(alpha=0.2, method=method).fit(
        [np.r_[np.full(10, np.nan), g[10:]] for g in garbage]).threshold(later), cp.threshold(later))
    assert cp.alarm_step(np.full(50, np.nan)) is None
    assert cp.alarm_step(np.r_[np.full(10, np.nan), np.full(40, 1e6)]) == 10
    # all-NaN successes say nothing: they are left out rather than counted
    with pytest.raises(ValueError, match="with a scored step"):
        FunctionalCP(alpha=0.2, method=method).fit([np.full(50, np.nan)] * 40)


def test_band_bounds_trajectory_false_alarms_with_unscored_warm_up():
    rng = np.random.default_rng(3)
    alpha, repetitions, alarms = 0.1, 600, 0
    for repetition in range(repetitions):
        cp = FunctionalCP(alpha=alpha, seed=repetition).fit(_warm_successes(rng, 40))
        alarms += cp.alarm_step(_warm_successes(rng, 1)[0]) is not None
    assert alarms / repetitions <= alpha + 3.5 * np.sqrt(alpha * (1 - alpha) / repetitions)


def test_band_modulation_floor_keeps_a_constant_stretch_from_alarming():
    """Successes identical over a stretch: an unfloored σ ≈ 1e-8 would alarm on a rounding difference there."""
    rng = np.random.default_rng(1)
    curves = [np.r_[np.zeros(20), rng.normal(size=30)] for _ in range(40)]
    new = np.r_[np.full(20, 1e-6), rng.normal(size=30) * 0.1]
    assert FunctionalCP(alpha=0.1).fit(curves).alarm_step(new) is None
    assert FunctionalCP(alpha=0.1, modulation_floor=0.0).fit(curves).alarm_step(new) is not None


def test_pooling_skips_unscored_steps_and_ranks_unscored_rollouts_lowest():
    scores = [np.array([np.nan, 0.2, 0.9]), np.array([np.nan, np.nan, np.nan]), np.array([np.nan, 0.1, 0.3])]
    pooled = max_pooled(scores)
    assert pooled[0] == 0.9 and pooled[2] == 0.3 and pooled[1] < 0.3
    assert unscored_count(scores) == 1
    assert first_scored_step(scores) == 1 and first_scored_progress(scores) == 0.5
    assert auc_max_pooled(scores, np.array([1, 0, 0])) == 1.0
    # per-step AUC: the scored steps 0.2, 0.9 (failure) against 0.1, 0.3 (success): 3 of 4 pairs ordered
    assert auc_per_step(scores, np.array([1, 0, 0])) == pytest.approx(0.75)


def test_calibration_check_is_the_exact_binomial_interval():
    alarm_progress = np.r_[np.full(18, np.nan), 0.5, 0.7]  # 18 of 20 successes quiet
    check = calibration_check(alarm_progress, np.zeros(20), alpha=0.1)
    assert check.tnr == 0.9 and check.successes == 20
    assert check.low == pytest.approx(0.6830, abs=1e-4) and check.high == pytest.approx(0.9877, abs=1e-4)
    assert not check.short
    loud = calibration_check(np.r_[np.full(10, np.nan), np.full(20, 0.5)], np.zeros(30), alpha=0.1)
    assert loud.short and loud.high < 0.9


def test_evaluate_reports_calibration_and_starts_the_ba_curve_where_the_detector_speaks():
    rng = np.random.default_rng(2)
    cp = FunctionalCP(alpha=0.2).fit(_warm_successes(rng, 30, warmup=25))
    test = _warm_successes(rng, 10, warmup=25) + [np.r_[np.full(25, np.nan), np.full(25, 50.0)]] * 5
    result = evaluate(test, np.r_[np.zeros(10), np.ones(5)], cp).as_dict()
    curve = result["ba_vs_progress"]
    assert np.isnan(curve["0.1"]) and np.isnan(curve["0.5"]) and np.isfinite(curve["0.6"])
    assert result["calibration"]["successes"] == 10 and result["auc"] == 1.0 and result["unscored"] == 0


def test_robust_scaling_ignores_outliers_clips_them_and_keeps_nan():
    rng = np.random.default_rng(0)
    normal = [rng.normal(size=(50, 2)) for _ in range(20)]
    frozen = [np.full((50, 2), -160.0) for _ in range(2)]  # H ≈ d·log(1e-10) of frozen windows
    robust = MetricScaler().fit(normal + frozen)
    clean = MetricScaler().fit(normal)
    # 9% outliers move the median by a quantile step and the IQR a little; they move the mean by 14
    np.testing.assert_allclose(robust.center_, clean.center_, atol=0.2)
    np.testing.assert_allclose(robust.scale_, clean.scale_, rtol=0.2)
    standard = MetricScaler("standard", None).fit(normal + frozen)
    assert (standard.center_ < -10).all() and standard.scale_.min() > 10 * robust.scale_.max()
    z = robust.transform(np.array([[np.nan, 0.0], [-160.0, 1e9]]))
    assert np.isnan(z[0, 0]) and z[1, 0] == -5.0 and z[1, 1] == 5.0
    again = MetricScaler.from_state(robust.to_state())
    np.testing.assert_array_equal(again.transform(normal[0]), robust.transform(normal[0]))
    with pytest.raises(ValueError, match="scaling must be one of"):
        MetricScaler("minmax")


def test_running_summary_is_causal_over_scored_steps():
    values = np.array([[np.nan], [1.0], [3.0], [2.0]])
    out = running_summary(values)
    assert np.isnan(out[0]).all()
    np.testing.assert_allclose(out[1:], [[1, 1, 1, 0], [2, 1, 3, 1], [2, 1, 3, np.sqrt(2 / 3)]])


def test_split_tops_calibration_up_with_training_successes():
    rollouts = make_synthetic_rollouts(100, seed=0, failure_rate=0.6, length=(10, 12), id_prefix="s")
    protocol = Protocol("id", "in-domain")
    plain = protocol.split(rollouts, seed=0)
    topped = protocol.split(rollouts, seed=0, min_calibration_successes=15)
    assert len(plain.calibration.successes()) == 8 and len(topped.calibration.successes()) == 15
    assert topped.moved_to_calibration == 7 and len(topped.train.successes()) == 24 - 7
    assert topped.test.episode_ids == plain.test.episode_ids
    ids = [set(part.episode_ids) for part in (topped.train, topped.calibration, topped.test)]
    assert not (ids[0] & ids[1]) and not (ids[1] & ids[2]) and sum(map(len, ids)) == 100
    capped = protocol.split(rollouts, seed=0, min_calibration_successes=100)  # never more than half of train's
    assert capped.moved_to_calibration == 12 and len(capped.train.successes()) == 12


def _with_checkpoint(rollouts: RolloutSet, sha: str) -> RolloutSet:
    return RolloutSet(r.replace(meta={"policy_id": "lerobot-act", "checkpoint_sha256": sha}) for r in rollouts)


def test_projections_are_keyed_by_the_checkpoint_not_the_display_name():
    first = _with_checkpoint(make_synthetic_rollouts(12, seed=0, policy="act", id_prefix="a"), "aaa")
    second = _with_checkpoint(make_synthetic_rollouts(12, seed=1, policy="act", id_prefix="b"), "bbb")
    assert first.infos[0].source != second.infos[0].source and first.infos[0].source.startswith("act@")
    detector = TriInfoDetector(projection="pca", hidden_size=4, epochs=1).fit(first + second)
    assert len(detector.signals_.projections) == 2
    routes = {source: note for source, note in detector.fit_notes().items() if source != "fusion"}
    assert set(routes) == {first.infos[0].source, second.infos[0].source}
    assert set(routes.values()) == {"fitted on the training rollouts"}
    with pytest.raises(ValueError, match="names several sources"):
        detector.monitor(source="act")
    assert detector.monitor(source=first.infos[0].source) is not None
    unseen = _with_checkpoint(make_synthetic_rollouts(6, seed=2, policy="act", id_prefix="c"), "ccc")
    with pytest.raises(ValueError, match="no projection was trained for source"):
        detector.score(unseen)
    for route, expected in (("fit", "refitted on its own"), ("transfer", "transferred from act@")):
        other = TriInfoDetector(projection="pca", hidden_size=4, epochs=1, unseen_source=route).fit(first)
        assert all(np.isfinite(s[29:]).all() for s in other.score(unseen))
        assert other.fit_notes()[unseen.infos[0].source].startswith(expected)


def test_paired_auc_gap_reads_the_interval_not_the_point():
    """A clearly better detector is 'above'; a copy is 'indistinguishable' with a zero gap; the sign is paired."""
    from harness.eval import paired_auc_gap

    rng = np.random.default_rng(0)
    groups_better, groups_same = [], []
    for _ in range(3):
        labels = np.r_[np.zeros(20), np.ones(20)]
        informed = labels * 2.0 + rng.normal(size=40)
        noise = rng.normal(size=40)
        groups_better.append((informed, noise, labels))
        groups_same.append((noise, noise.copy(), labels))
    better = paired_auc_gap(groups_better)
    assert better.verdict == "above" and better.low > 0 and better.rollouts == 120
    assert paired_auc_gap([(b, a, y) for a, b, y in groups_better]).verdict == "below"
    same = paired_auc_gap(groups_same)
    assert same.gap == 0 and same.low == 0 and same.high == 0 and same.verdict == "indistinguishable"
    assert paired_auc_gap([(np.ones(4), np.ones(4), np.zeros(4))]).verdict == "undefined"


def test_pooled_auc_is_the_mean_over_groups_with_an_interval_that_narrows_with_more_rollouts():
    from harness.eval import binary_auc, pooled_auc

    rng = np.random.default_rng(2)

    def groups(n_groups, size):
        out = []
        for _ in range(n_groups):
            labels = np.r_[np.zeros(size), np.ones(size)]
            out.append((labels * 1.0 + rng.normal(size=2 * size), labels))
        return out

    few = groups(2, 15)
    pooled = pooled_auc(few)
    assert pooled.auc == pytest.approx(np.mean([binary_auc(y, s) for s, y in few]))
    assert pooled.low < pooled.auc < pooled.high and pooled.rollouts == 60 and pooled.groups == 2
    many = pooled_auc(groups(8, 60))
    assert many.high - many.low < (pooled.high - pooled.low) / 2
    one_class = pooled_auc(few + [(np.ones(5), np.zeros(5))])
    assert one_class.groups == 2 and one_class.auc == pooled.auc
    assert np.isnan(pooled_auc([(np.ones(5), np.zeros(5))]).auc)


def test_floor_table_pairs_each_seed_with_the_floor_on_the_same_rollouts():
    """The floor table joins a detector's and its floor's test rollouts per seed, and flags only a real gap.

    The detector's plugin declares ``floor_match=("metrics",)``: ``det a`` runs on another metric set than the
    floor's only entry, so it has no floor to be judged by."""
    import pandas as pd

    from harness.report.tables import floor_table, with_pooled

    rng = np.random.default_rng(1)
    cells, rollouts = [], []
    for seed in (0, 1):
        labels = np.r_[np.zeros(25), np.ones(25)]
        for detector, floor, metrics, strength in (("det", "det-floor", "a,b", 0.0), ("det-floor", None, "a,b", 3.0),
                                                   ("det a", "det-floor", "a", 0.0)):
            cell = f"{detector}-{seed}"
            cells.append({"rule": "fcp", "cell": cell, "protocol_label": "p", "detector": detector,
                          "detector_id": detector.split()[0], "seed": seed, "auc": 0.0, "floor": floor,
                          "floor_match": ("metrics",) if floor else (),
                          "params": {"metrics": metrics.split(","), "window": 30}})
            for index, label in enumerate(labels):
                curve = np.r_[np.nan, strength * label + rng.normal(size=9), 99.0]  # the last step is cut off
                rollouts.append({"cell": cell, "episode_id": f"e{index}", "label": int(label), "scores": curve,
                                 "scored_length": 10})
    table = floor_table(pd.DataFrame(cells), pd.DataFrame(rollouts))
    assert len(table) == 1
    row = table.iloc[0]
    assert row["detector"] == "det" and row["floor"] == "det-floor" and row["n"] == 2 and row["rollouts"] == 100
    assert row["gap_high"] < 0 and row["verdict"] == "below" and bool(row["below_floor"])
    # A report pools once (with_pooled) and hands the pooled frame to every table: the same table, and the
    # pooled scores are the maxima over the scored steps (99.0, past scored_length, is cut off).
    pooled = with_pooled(pd.DataFrame(rollouts))
    assert with_pooled(pooled) is pooled and pooled["pooled"].max() < 99.0
    pd.testing.assert_frame_equal(floor_table(pd.DataFrame(cells), pooled), table)


def test_paired_gaps_compare_named_labels_per_protocol_where_both_ran():
    """An ablation's pairs (a GRU against a LogReg on one metric, say): one row per protocol where both labels
    ran, the gap's interval over the same rollouts, and no row where the other label is missing."""
    import pandas as pd

    from harness.report.tables import paired_gaps_table

    rng = np.random.default_rng(7)
    labels = np.repeat([0, 1], 30)
    runs = {("gru", "p"): 2.5, ("logreg", "p"): 0.0, ("gru", "q"): 0.0, ("logreg", "q"): 0.0, ("gru", "r"): 2.5}
    cells = [{"rule": "fcp", "cell": f"{d}/{p}", "protocol_label": p, "detector": d, "seed": 0, "auc": 0.5}
             for d, p in runs]
    rollouts = [{"cell": f"{d}/{p}", "episode_id": f"e{i}", "label": int(y), "scored_length": 6,
                 "scores": np.r_[strength * y + rng.normal(size=6)]}
                for (d, p), strength in runs.items() for i, y in enumerate(labels)]
    table = paired_gaps_table(pd.DataFrame(cells), pd.DataFrame(rollouts), [("gru", "logreg")]).set_index(
        "protocol_label")
    assert sorted(table.index) == ["p", "q"] and set(table["other"]) == {"logreg"}
    assert table.loc["p", "verdict"] == "above" and table.loc["p", "gap_low"] > 0
    assert table.loc["q", "verdict"] == "indistinguishable" and table.loc["q", "rollouts"] == 60


def test_ranking_table_ranks_each_kind_on_the_mean_over_its_cells_and_leaves_the_references_unranked():
    """Two kinds, two protocols of one kind, two seeds: a strong, a weak and a reference detector. Each row's AUC is
    the mean of its cells' AUCs on their test rollouts, with an interval around it; the reference has no rank,
    and neither has a detector that covers one of the kind's two protocols, though it scores highest."""
    import pandas as pd

    from harness.eval import binary_auc, max_pooled
    from harness.leaderboard.views import Views
    from harness.report import Report
    from harness.report.tables import auc_table, pooled_scores, ranking_table

    rng = np.random.default_rng(3)
    cells, rollouts, cell_aucs = [], [], {}
    layout = (("in-domain", "id: a"), ("in-domain", "id: b"), ("cross-task", "ct: a"))
    for kind, protocol in layout:
        for seed in (0, 1):
            labels = np.r_[np.zeros(30), np.ones(30)]
            for detector, strength, reference in (("strong", 2.0, None), ("weak", 0.3, None),
                                                  ("oracle", 3.0, "ceiling"), ("narrow", 4.0, None)):
                if kind == "cross-task" and detector == "weak":
                    continue  # n/a there: one kind covers fewer detectors
                if detector == "narrow" and protocol != "id: a":
                    continue  # n/a on one of the kind's two protocols: shown, not ranked, though it scores highest
                cell = f"{detector}-{protocol}-{seed}"
                curves = [np.r_[strength * label + rng.normal(size=5), np.nan] for label in labels]
                cell_aucs[cell] = binary_auc(labels, max_pooled([c[:5] for c in curves]))
                cells.append({"rule": "fcp", "cell": cell, "protocol_label": protocol, "kind": kind,
                              "detector": detector, "detector_id": detector, "seed": seed, "auc": cell_aucs[cell],
                              "reference": reference})
                rollouts += [{"cell": cell, "episode_id": f"e{i}", "label": int(y), "scores": c, "scored_length": 5}
                             for i, (y, c) in enumerate(zip(labels, curves))]
    cells = pd.DataFrame(cells)
    pooled = pooled_scores(cells, pd.DataFrame(rollouts))
    assert len(pooled) == 18 * 60 and set(pooled["kind"]) == {"in-domain", "cross-task"}
    table = ranking_table(pooled)
    assert list(zip(table["kind"], table["detector"])) == [
        ("cross-task", "strong"), ("cross-task", "oracle"),
        ("in-domain", "strong"), ("in-domain", "weak"), ("in-domain", "narrow"), ("in-domain", "oracle")]
    assert table["rank"].isna().tolist() == [False, True, False, False, True, True]
    narrow = table[table["detector"] == "narrow"].iloc[0]
    assert narrow["protocols"] == 1 and narrow["auc"] > table["auc"][table["detector"] == "strong"].max()
    shown = Views({}, Report({"ranking": table}, None), [], []).ranking()
    assert shown["detector"].tolist()[2:] == ["strong", "weak", "narrow (partial)", "oracle (ceiling)"]
    assert table["rank"].dropna().tolist() == [1, 1, 2]
    row = table[(table["kind"] == "in-domain") & (table["detector"] == "weak")].iloc[0]
    expected = np.mean([cell_aucs[f"weak-{p}-{s}"] for p in ("id: a", "id: b") for s in (0, 1)])
    assert row["auc"] == pytest.approx(expected) and row["auc_low"] < row["auc"] < row["auc_high"]
    assert (row["protocols"], row["cells"], row["rollouts"]) == (2, 4, 240)
    per_protocol = auc_table(cells, pooled).set_index(["detector", "protocol_label"])
    assert per_protocol.loc[("strong", "ct: a"), "auc_mean"] == pytest.approx(
        np.mean([cell_aucs["strong-ct: a-0"], cell_aucs["strong-ct: a-1"]]))
    assert per_protocol.loc[("strong", "ct: a"), "auc_low"] < per_protocol.loc[("strong", "ct: a"), "auc_high"]


def test_variants_are_left_out_of_the_ranking_and_are_nobody_s_best_other():
    """An ablation row of a detector that also runs at its defaults ("det + x") is a variant: the ranking and
    the best-other pairs leave it out although it scores highest. A detector that runs only under a label
    ("solo[a]") is ranked as itself."""
    import pandas as pd

    from harness.report.tables import best_other_table, pooled_scores, ranking_table, variant_labels

    rng = np.random.default_rng(11)
    labels = np.r_[np.zeros(30), np.ones(30)]
    cells, rollouts = [], []
    for detector, detector_id, strength in (("det", "det", 2.0), ("det + x", "det", 5.0), ("solo[a]", "solo", 0.2)):
        cell = f"{detector}-0"
        cells.append({"rule": "fcp", "cell": cell, "protocol_label": "p", "kind": "in-domain", "detector": detector,
                      "detector_id": detector_id, "seed": 0, "auc": 0.5, "reference": None})
        rollouts += [{"cell": cell, "episode_id": f"e{i}", "label": int(y), "scored_length": 4,
                      "scores": strength * y + rng.normal(size=4)} for i, y in enumerate(labels)]
    cells, rollouts = pd.DataFrame(cells), pd.DataFrame(rollouts)
    assert variant_labels(cells).tolist() == [False, True, False]
    pooled = pooled_scores(cells, rollouts)
    assert pooled.groupby("detector")["variant"].first().to_dict() == {"det": False, "det + x": True,
                                                                        "solo[a]": False}
    assert ranking_table(pooled)["detector"].tolist() == ["det", "solo[a]"]
    assert ranking_table(pooled.drop(columns="variant"))["detector"].tolist()[0] == "det + x"  # an older board
    best = best_other_table(cells.assign(auc=[0.7, 0.99, 0.6]), rollouts).set_index("detector")
    assert sorted(best.index) == ["det", "solo[a]"] and best.loc["solo[a]", "best_other"] == "det"


def test_intervals_do_not_depend_on_the_cell_keys_only_on_protocol_and_seed():
    """A cell key hashes the code that ran, so a plugin edit renames every cell of that detector with identical
    scores. Renaming the cells so that their keys sort the other way round leaves every bootstrap interval
    (pooled AUC, ranking, paired gaps, modes) exactly as it was; reordering the seeds does move them, which
    shows the order matters and is taken from the seeds."""
    import pandas as pd

    from harness.report.tables import (
        auc_table,
        best_other_table,
        mode_auc_table,
        pooled_scores,
        ranking_table,
    )

    rng = np.random.default_rng(8)
    labels = np.r_[np.zeros(25), np.ones(15)]
    cells, rollouts = [], []
    for protocol in ("p", "q"):
        for seed in (0, 1, 2):
            for detector, strength in (("det", 1.0), ("other", 0.5)):
                cell = f"{detector}-{protocol}-{seed}"
                cells.append({"rule": "fcp", "cell": cell, "protocol_label": protocol, "kind": "in-domain",
                              "detector": detector, "detector_id": detector, "seed": seed,
                              "auc": 0.6 + 0.1 * (detector == "det"), "reference": None})
                rollouts += [{"cell": cell, "episode_id": f"e{i}", "label": int(y), "scored_length": 4,
                              "failure_mode": "drift" if y else "none",
                              "scores": strength * y + rng.normal(size=4)} for i, y in enumerate(labels)]
    cells, rollouts = pd.DataFrame(cells), pd.DataFrame(rollouts)

    def intervals(cells: pd.DataFrame, rollouts: pd.DataFrame) -> list[float]:
        pooled = pooled_scores(cells, rollouts)
        tables = (ranking_table(pooled).sort_values("detector"),
                  auc_table(cells, pooled).sort_values(["detector", "protocol_label"]),
                  best_other_table(cells, rollouts).sort_values(["protocol_label", "detector"]),
                  mode_auc_table(cells, rollouts).sort_values(["protocol_label", "detector"]))
        return [float(value) for table in tables for column in ("auc_low", "auc_high", "gap_low", "gap_high")
                if column in table for value in table[column]]

    before = intervals(cells, rollouts)
    ranks = {cell: index for index, cell in enumerate(sorted(cells["cell"], reverse=True))}
    rename = {cell: f"{ranks[cell]:02d}-renamed" for cell in cells["cell"]}
    assert sorted(rename, key=rename.get) != sorted(rename)  # the keys now sort the other way round
    assert intervals(cells.replace({"cell": rename}), rollouts.replace({"cell": rename})) == before
    reseeded = cells.assign(seed=cells["seed"].map({0: 2, 1: 1, 2: 0}))
    assert intervals(reseeded, rollouts) != before


def test_mode_auc_table_scores_each_mode_against_every_success():
    """A detector that sees drift but not freeze: drift's AUC is high, freeze's is at chance, natural failures
    (failure_mode "none" or missing) are their own mode, and each row counts its failures and the successes
    over both seeds; the successes are the same rows for every mode."""
    import pandas as pd

    from harness.eval import binary_auc
    from harness.report.tables import NATURAL, mode_auc_table

    rng = np.random.default_rng(5)
    cells, rollouts, per_seed = [], [], {}
    for seed in (0, 1):
        cell = f"det-{seed}"
        cells.append({"rule": "fcp", "cell": cell, "protocol_label": "p", "detector": "det", "seed": seed,
                      "reference": None})
        modes = ["none"] * 20 + ["drift"] * 10 + ["freeze"] * 10 + [None] * 5
        labels = [0] * 20 + [1] * 25
        pooled = []
        for index, (mode, label) in enumerate(zip(modes, labels)):
            shift = 3.0 if mode == "drift" else 0.0
            curve = np.r_[np.nan, shift + rng.normal(size=4)]
            pooled.append(np.nanmax(curve))
            rollouts.append({"cell": cell, "episode_id": f"e{index}", "label": label, "scores": curve,
                             "scored_length": 5, "failure_mode": mode})
        per_seed[seed] = (np.array(pooled), np.array(labels), np.array(modes, dtype=object))
    table = mode_auc_table(pd.DataFrame(cells), pd.DataFrame(rollouts)).set_index("failure_mode")
    assert set(table.index) == {"drift", "freeze", NATURAL}
    for mode, wanted in (("drift", ["drift"]), ("freeze", ["freeze"]), (NATURAL, ["none", None])):
        expected = []
        for pooled, labels, modes in per_seed.values():
            keep = (labels == 0) | np.isin(modes, wanted)
            expected.append(binary_auc(labels[keep], pooled[keep]))
        assert table.loc[mode, "auc"] == pytest.approx(np.mean(expected))
        assert table.loc[mode, "auc_low"] <= table.loc[mode, "auc"] <= table.loc[mode, "auc_high"]
    assert table.loc["drift", "auc"] > 0.95 and table.loc["drift", "auc_low"] > 0.85
    assert table.loc["freeze", "auc_low"] < 0.5 < table.loc["freeze", "auc_high"]
    assert table["successes"].tolist() == [40, 40, 40] and table["cells"].tolist() == [2, 2, 2]
    assert table.loc["drift", "failures"] == 20 and table.loc[NATURAL, "failures"] == 10
