"""What a leaderboard shows: the report's tables laid out for reading, shared by the Markdown and HTML pages."""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from harness.report import Report, slug
from harness.report.frame import RULE_NAMES, UNPLANNED
from harness.report.tables import TIED_PAIRS_MARK, mean_std_pivot
from harness.report.terminal import MISSING


#: The AUC table's mark on an entry whose test pairs are mostly tied (:data:`TIED_PAIRS_MARK`).
TIED_MARK = "≡"


@dataclass(frozen=True)
class Section:
    """A titled table (and the note under it) of a page; a detector-indexed table shows its index as a column."""

    title: str
    table: pd.DataFrame
    note: str = ""

    def rows(self) -> pd.DataFrame:
        """The table with a named index turned into its first column, numbers at three decimals."""
        table = self.table.reset_index() if self.table.index.name else self.table
        return table.round(3)

    def markdown(self) -> str:
        rows = self.rows()
        return rows.astype(object).where(rows.notna(), MISSING).to_markdown(index=False)

    def html(self) -> str:
        """An HTML ``table.board``; each cell carries its sort key (:func:`sort_key`) in ``data-key``."""
        rows = self.rows()
        head = "".join(f"<th>{html.escape(str(name))}</th>" for name in rows.columns)
        body = "".join(
            "<tr>" + "".join(f'<td data-key="{html.escape(sort_key(value), quote=True)}">'
                             f"{html.escape(MISSING if _missing(value) else str(value))}</td>" for value in row) + "</tr>"
            for row in rows.itertuples(index=False))
        return f'<table class="board"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


_LEADING_NUMBER = re.compile(r"\s*([-+−]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")


def _missing(value: Any) -> bool:
    """No value: None, NaN, NA, or the tables' own mark for one (:data:`MISSING`)."""
    return bool(pd.api.types.is_scalar(value) and pd.isna(value)) or value == MISSING


def sort_key(value: Any) -> str:
    """How the HTML page sorts a cell: its number (a number, or the number a text starts with, as in
    ``0.71 ± 0.05`` or ``0.64 [0.52, 0.75]``), else its text; empty for a missing value, which sorts last."""
    if _missing(value):
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, float, np.integer, np.floating)):
        return repr(float(value))
    match = _LEADING_NUMBER.match(str(value))
    if match:
        return repr(float(match.group(1).replace("−", "-")))
    return str(value)


@dataclass(frozen=True)
class Views:
    header: dict[str, Any]
    report: Report
    detectors: list[str]
    protocols: list[str]

    # -- the leaderboard tables ------------------------------------------------------------------
    def ranking(self) -> pd.DataFrame:
        """The ranking per protocol kind: rank, detector, mean AUC [95% interval] over the kind's cells, and how
        many protocols and cells it covers; after each kind's ranked rows, the detectors that cover only some
        of its protocols (unranked, marked "partial", ``protocols`` saying how many), then its references
        (ceiling, floor)."""
        table = self.report.tables.get("ranking", pd.DataFrame())
        if table.empty:
            return pd.DataFrame()
        labels = [_ranking_label(detector, rank, reference)
                  for detector, rank, reference in zip(table["detector"], table["rank"], table["reference"])]
        return pd.DataFrame({
            "kind": table["kind"], "rank": table["rank"], "detector": labels,
            "AUC [95%]": [_with_interval(a, low, high) for a, low, high in
                          zip(table["auc"], table["auc_low"], table["auc_high"])],
            "protocols": table["protocols"], "cells": table["cells"], "test rollouts": table["rollouts"]})

    def auc(self, detector: str | None = None, protocol: str | None = None) -> pd.DataFrame:
        """Mean ± std AUC per detector and protocol with the 95% interval of the mean: the detectors by mean
        AUC, then the references (the ceiling and the floor), which are not ranked."""
        table = self.report.tables["auc"]
        wide = mean_std_pivot(table, "detector", "protocol_label", "auc", interval=("auc_low", "auc_high"))
        if "tied_pairs" in table:  # a board published before the column has no marks
            tied = table.pivot_table(index="detector", columns="protocol_label", values="tied_pairs", aggfunc="first")
            marked = tied.reindex(index=wide.index, columns=wide.columns) >= TIED_PAIRS_MARK
            wide = wide.where(~marked, wide + " " + TIED_MARK)
        order = table.groupby("detector")["auc_mean"].mean().sort_values(ascending=False).index
        references = set(table.loc[table["reference"].notna(), "detector"])
        order = [d for d in order if d not in references] + [d for d in order if d in references]
        wide = wide.reindex([d for d in order if d in wide.index])
        wide.columns.name, wide.index.name = None, "detector"
        return _select(wide, detector, protocol)

    def headroom(self, detector: str | None = None, protocol: str | None = None) -> pd.DataFrame:
        """The share of the reference gap each detector closes, per protocol (empty without both references)."""
        table = self.report.tables["headroom"]
        if table.empty:
            return pd.DataFrame(index=pd.Index([], name="detector"))
        wide = table.pivot_table(index="detector", columns="protocol_label", values="closed")
        order = table.groupby("detector")["closed"].mean().sort_values(ascending=False).index
        wide = wide.reindex(order).round(2)
        wide.columns.name, wide.index.name = None, "detector"
        return _select(wide, detector, protocol)

    def failure_modes(self, detector: str | None = None, protocol: str | None = None) -> pd.DataFrame:
        """AUC [95%] of each failure mode's test failures against every test success, per protocol and
        detector (rows) and mode (columns), each with its failure count; empty on a board published before the
        table existed."""
        table = self.report.tables.get("auc_by_mode", pd.DataFrame())
        if detector is not None and not table.empty:
            table = table[table["detector"] == detector]
        if protocol is not None and not table.empty:
            table = table[table["protocol_label"] == protocol]
        if table.empty:
            return pd.DataFrame()
        text = table.assign(_text=[f"{_with_interval(r.auc, r.auc_low, r.auc_high)} · {r.failures}"
                                   for r in table.itertuples()])
        wide = text.pivot_table(index=["protocol_label", "detector"], columns="failure_mode", values="_text",
                                aggfunc="first").fillna(MISSING)
        wide.columns.name = None
        return wide.reset_index().rename(columns={"protocol_label": "protocol"})

    def balanced_accuracy(self, rule: str, detector: str | None = None,
                          protocol: str | None = None) -> list[Section]:
        alpha = self.report.tables["alpha"]
        sections = []
        for value in sorted(alpha.loc[alpha["rule"] == rule, "alpha"].unique()):
            rows = alpha[(alpha["rule"] == rule) & (alpha["alpha"] == value)]
            wide = rows.pivot_table(index="detector", columns="protocol_label", values="balanced_accuracy")
            wide.columns.name, wide.index.name = None, "detector"
            title = f"First-alarm balanced accuracy, {RULE_NAMES[rule]}, α = {value:g}"
            sections.append(Section(title, _select(wide, detector, protocol)))
        return sections

    def not_applicable(self, detector: str | None = None, protocol: str | None = None) -> pd.DataFrame:
        status = self.report.tables["status"]
        rows = status[status["status"] != "ok"]
        if detector is not None:
            rows = rows[rows["detector"] == detector]
        if protocol is not None:
            rows = rows[rows["protocol"] == protocol]
        return rows.drop_duplicates(["protocol", "detector", "status", "reason"]).reset_index(drop=True)

    def calibration(self, rule: str = "fcp", detector: str | None = None, protocol: str | None = None) -> Section:
        """The calibration check as a wide table: pooled TNR [95% interval] per detector and protocol, per α."""
        table = self.report.tables["calibration" if rule == "fcp" else "calibration_pointwise"]
        if detector is not None:
            table = table[table["detector"] == detector]
        if protocol is not None:
            table = table[table["protocol_label"] == protocol]
        if table.empty:
            wide = pd.DataFrame(index=pd.Index([], name="detector"))
        else:
            text = table.assign(check=[f"{r.tnr_pooled:.2f} [{r.tnr_low:.2f}, {r.tnr_high:.2f}]" + (" ✗" if r.short
                                       else "") for r in table.itertuples()],
                                column=table["protocol_label"] + " · α=" + table["alpha"].map("{:g}".format))
            wide = text.pivot_table(index="detector", columns="column", values="check", aggfunc="first")
            wide.columns.name, wide.index.name = None, "detector"
        return Section(f"Calibration check, {RULE_NAMES[rule]}: TNR on test successes [exact 95% interval]", wide,
                       "A threshold calibrated at α promises TNR ≥ 1 − α on successes (no alarm anywhere). "
                       "Pooled over the seeds' test successes; ✗ marks an interval wholly below 1 − α.")

    def floors(self) -> Section:
        """Each detector against its declared sanity floor, per protocol."""
        return Section("Sanity floors: each detector against its declared floor (AUC)", self.report.tables["floor"],
                       "A detector's floor (declared by its plugin) is a simpler detector on the same information "
                       "that it must match. gap is the mean AUC difference over seeds on the same test rollouts, "
                       "with a paired bootstrap 95% interval; below_floor marks a protocol where the interval lies "
                       "wholly below 0, and indistinguishable one where it contains 0.")

    def best_other(self, detector: str | None = None, protocol: str | None = None) -> Section:
        """Each ranked detector against the best other one of its protocol, with the paired interval."""
        table = self.report.tables["best_other"]
        if detector is not None:
            table = table[(table["detector"] == detector) | (table["best_other"] == detector)]
        if protocol is not None:
            table = table[table["protocol_label"] == protocol]
        return Section("Paired test: each detector against the best other detector (AUC)", table,
                       "best_other is the detector with the highest mean AUC on the protocol besides this one "
                       "(references are not ranked), so the leader's row is its margin over the runner-up. gap is "
                       "the mean AUC difference over seeds on the same test rollouts, with a paired bootstrap 95% "
                       "interval; indistinguishable means the interval contains 0: the order is within the noise "
                       "of the test set.")

    def modes(self) -> pd.DataFrame:
        accuracy, lead = self.report.tables["attribution_accuracy"], self.report.tables["lead_time"]
        return lead.merge(accuracy.rename(columns={"n": "n_attributed"}), on="detector", how="left")

    def sections(self, detector: str | None = None, protocol: str | None = None) -> list[Section]:
        """Every table of a page: the whole leaderboard, or one detector's or one protocol's share of it."""
        sections = []
        ranking = self.ranking()
        if detector is None and protocol is None and not ranking.empty:
            sections.append(Section("Ranking per protocol kind", ranking,
                                    "Mean max-pooled AUC over every protocol and seed of the kind, with the "
                                    "stratified bootstrap 95% interval of that mean (every cell's test rollouts "
                                    "resampled, the splits held fixed: it is the test sets' noise, not the "
                                    "spread between seeds, which the AUC table's ± shows); rank 1 is the "
                                    "highest. The ceiling (privileged state, not "
                                    "deployable) and the chance floor are shown under each kind and not ranked; "
                                    "variants of a detector (ablation rows, swept values) are left to the AUC "
                                    "table. "
                                    "Overlapping intervals do not settle an order: the paired tests against the "
                                    "best other detector below do, per protocol."))
        sections.append(Section("AUC (mean ± std over seeds [95% interval])", self.auc(detector, protocol),
                                "Max-pooled score AUC on the test rollouts; higher is better. The interval is the "
                                "stratified bootstrap 95% interval of the mean over seeds, with each seed's split "
                                "held fixed (the ± is the spread between seeds). Reference detectors "
                                "(a ceiling on privileged state, a chance floor) are listed last and not ranked. "
                                f"{TIED_MARK}: at least {TIED_PAIRS_MARK:.0%} of the failure–success test pairs "
                                "have equal scores (mean over seeds; the report's auc table, tied_pairs), so the "
                                "AUC is mostly the ½ that a tie counts: the detector gives nearly every rollout "
                                "one score there, and an AUC near 0.5 means no opinion, not chance ranking."))
        headroom = self.headroom(detector, protocol)
        if not headroom.empty:
            sections.append(Section("Share of the ceiling-over-chance gap closed", headroom,
                                    "(AUC − floor AUC) / (ceiling AUC − floor AUC), from the means over seeds: 1 "
                                    "matches the ceiling (privileged state, not deployable), 0 is chance; above 1 the "
                                    "detector beats the ceiling, which then is none (see the report's headroom "
                                    "table, above_ceiling)."))
        best_other = self.best_other(detector, protocol)
        if not best_other.table.empty:
            sections.append(best_other)
        modes = self.failure_modes(detector, protocol) if detector or protocol else pd.DataFrame()
        if not modes.empty:
            sections.append(Section("AUC by failure mode [95% interval] · failures", modes,
                                    "Each mode's test failures against every test success of the protocol "
                                    "(max-pooled scores, the mean over seeds): which failures a detector sees. "
                                    "natural: failures no injection caused. The ceiling reads the privileged "
                                    "state only, so a failure that shows in the actions first can be invisible "
                                    "to it. Few failures make wide intervals."))
        sections += self.balanced_accuracy("fcp", detector, protocol)
        sections.append(self.calibration("fcp", detector, protocol))
        sections += self.balanced_accuracy("fcp-pointwise", detector, protocol)
        sections.append(self.calibration("fcp-pointwise", detector, protocol))
        sections += self.balanced_accuracy("native", detector, protocol)
        if not self.report.tables["floor"].empty and detector is None and protocol is None:
            sections.append(self.floors())
        missing = self.not_applicable(detector, protocol)
        if not missing.empty:
            sections.append(Section("Cells not scored", missing, "n/a: the detector does not apply to the data "
                                    "(the reason says why); error: a failure, retried by the next run."))
        if protocol is None:
            modes = self.modes()
            if detector is not None:
                modes = modes[modes["detector"] == detector]
            if not modes.empty:
                sections.append(Section("Injected failures: detection delay and mode attribution", modes,
                                        "delay = first-alarm step − injected onset (steps; negative: before the "
                                        "onset); accuracy over freeze / drift / phantom_grasp injections."))
            latency = self.report.tables["latency"]
            if detector is not None:
                plugins = self.report.tables["plugins"]
                latency = latency[latency["detector"] == detector]
                sections.insert(0, Section("Plugin", plugins[plugins["detector"] == detector],
                                           "The package that registered this detector, its version, the hash of "
                                           "the code its cells were keyed by, its summary and the parameters the "
                                           "matrix set."))
            sections.append(Section("Cost per step: one online monitor update and batch scoring (µs, median "
                                    "over cells)", latency))
            compute = self.report.tables.get("compute", pd.DataFrame())
            if detector is None and not compute.empty:
                sections.append(Section("Compute: where the run's time went (seconds per detector)", compute,
                                        "Summed over each detector's ok cells, its variants included: fitting, "
                                        "scoring, and the whole cell (every stage, in the process that ran "
                                        "it); share is its part of all the cells' time. With several workers "
                                        "the wall clock is shorter than the sum."))
            start = self.report.tables["scoring_start"]
            if detector is not None:
                start = start[start["detector"] == detector]
            sections.append(Section("First scored step", start, "Steps before it are NaN (no opinion yet, e.g. "
                                    "before the first full window): they never alarm and are not pooled."))
        if detector is None and protocol is None:
            sections += self.plugin_sections()
        return sections

    def plugin_sections(self) -> list[Section]:
        """The tables the plugins' report sections contributed (Tri-Info's studies, say), each under its title,
        in the layout the section gives for a board."""
        return [Section(table.title, table.shown(), table.note)
                for contributed in self.report.sections.values() for table in contributed if not table.table.empty]

    # -- figures --------------------------------------------------------------------------------------
    def figures(self, detector: str | None = None, protocol: str | None = None) -> list[str]:
        """Report PNG names (relative to the report folder) relevant to a page."""
        names = self.report.files["png"]
        if protocol is not None:
            return [n for n in names if n == f"ba_{slug(protocol)}.png"]
        if detector is not None:
            return [n for n in names if n == f"confusion_{slug(detector)}.png"]
        return list(names)

    # -- Markdown ---------------------------------------------------------------------------------------
    def markdown(self) -> str:
        h = self.header
        lines = [f"# Leaderboard: {h['name']}", "",
                 f"failbench {h['version']} · matrix `{h['matrix']}` · config hash `{h['config_hash']}` · "
                 f"published {h['date']}", "",
                 "Stores: " + ", ".join(f"`{name}` ({fingerprint})" for name, fingerprint in h["stores"].items()),
                 ""]
        if h.get("plugins"):
            lines += ["Plugins: " + ", ".join(f"`{name}` {version}" for name, version in h["plugins"].items()), ""]
        for section in self.sections():
            lines += [f"## {section.title}", "", section.markdown(), ""]
            if section.note:
                lines += [section.note, ""]
        lines += ["## Figures", ""] + [f"![{name}](report/{name})" for name in self.figures()] + [""]
        if h.get("notes"):  # the long notes last: a reader meets the ranked table first
            lines += ["## Notes", "", h["notes"].strip(), ""]
        return "\n".join(lines)


def _ranking_label(detector: str, rank: object, reference: object) -> str:
    """A ranking row's name: a reference with its role ("oracle (ceiling)"), a ranked detector as it is, and an
    unranked one that covers only some of the kind's protocols marked "(partial)"."""
    if pd.notna(reference):
        return f"{detector} ({reference})"
    return detector if pd.notna(rank) else f"{detector} (partial)"


def _with_interval(value: float, low: float, high: float) -> str:
    """``0.71 [0.65, 0.77]``; just the value where the interval is undefined."""
    if pd.isna(value):
        return MISSING
    return f"{value:.2f}" if pd.isna(low) or pd.isna(high) else f"{value:.2f} [{low:.2f}, {high:.2f}]"


def _select(wide: pd.DataFrame, detector: str | None, protocol: str | None) -> pd.DataFrame:
    if detector is not None:
        wide = wide.loc[[d for d in wide.index if d == detector]]
    if protocol is not None:
        wide = wide[[c for c in wide.columns if c == protocol]]
    return wide


def build_views(report: Report, header: dict[str, Any]) -> Views:
    status = report.tables["status"]
    auc = report.tables["auc"]
    protocols = sorted(set(auc["protocol_label"]))
    planned = status[status["status"] != UNPLANNED]  # a cell the matrix no longer plans gets no detector page
    return Views(header, report, sorted(set(planned["detector"])), protocols)
