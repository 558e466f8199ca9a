"""The example's own report section: the detector's AUC against the smoothing each cell ran with."""

from __future__ import annotations

from harness.report.sections import ReportSection, ReportTable, RunTables
from harness.report.tables import mean_std, one_row_per_cell


class SmoothingStudy(ReportSection):
    detectors = ("embedding-jerk",)

    def tables(self, run: RunTables) -> list[ReportTable]:
        cells = one_row_per_cell(run.cells_of(self.detectors))
        cells = cells.assign(smoothing=cells["params"].map(lambda params: params["smoothing"]))
        return [ReportTable("embedding_jerk_smoothing", "Embedding jerk: AUC against its smoothing",
                            mean_std(cells, ["protocol_label", "smoothing"], "auc"),
                            "One row per protocol and smoothing the matrix ran.")]
