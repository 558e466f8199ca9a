"""The leaderboard's static HTML site: an index page, and a page per detector and per protocol.

Plain HTML with inline CSS, relative links and one inline script (:data:`SORT_SCRIPT`: a click on a column
header sorts that table by the column, by each cell's ``data-key``), and no external assets, so the pages
work from ``file://`` and from any static host, without a server.
"""

from __future__ import annotations

import html
from pathlib import Path

from markdown_it import MarkdownIt

from harness.atomic import atomic_write_text
from harness.leaderboard.views import Section, Views
from harness.report import slug

_STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 72em; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ddd; }
table.board { border-collapse: collapse; margin: .6em 0; font-variant-numeric: tabular-nums; }
table.board th, table.board td { border: 1px solid #ccc; padding: .25em .6em; text-align: right; }
table.board th { background: #f3f3f3; } table.board td:first-child, table.board th:first-child { text-align: left; }
.meta { color: #555; } .note { color: #555; font-size: .9em; } nav a { margin-right: 1em; }
figure { display: inline-block; margin: .5em 1em .5em 0; } figure img { max-width: 34em; border: 1px solid #eee; }
table.board th { cursor: pointer; } table.board th[data-order="ascending"]::after { content: " ▲"; }
table.board th[data-order="descending"]::after { content: " ▼"; }
"""

#: Sorts a ``table.board`` by a clicked header: numbers numerically, texts alphabetically, cells without a key
#: last; the first click sorts descending (the best AUC first), the next ascending.
SORT_SCRIPT = """<script>
document.querySelectorAll("table.board").forEach(function (table) {
  table.querySelectorAll("thead th").forEach(function (header, column) {
    header.addEventListener("click", function () {
      var order = header.dataset.order === "descending" ? "ascending" : "descending";
      table.querySelectorAll("thead th").forEach(function (other) { delete other.dataset.order; });
      header.dataset.order = order;
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[column].dataset.key, y = b.cells[column].dataset.key;
        if (x === "" || y === "") { return (x === "") - (y === ""); }
        var nx = Number(x), ny = Number(y);
        var ascending = isNaN(nx) || isNaN(ny) ? x.localeCompare(y) : nx - ny;
        return order === "ascending" ? ascending : -ascending;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
});
</script>"""


def write_site(out: Path, views: Views) -> list[Path]:
    """Write ``index.html``, ``detectors/<slug>.html`` and ``protocols/<slug>.html``; returns the pages."""
    index = _page(views, "Leaderboard: " + views.header["name"], views.sections(), views.figures(), depth=0,
                  navigation=True)
    pages = [atomic_write_text(out / "index.html", index)]
    for detector in views.detectors:
        pages.append(atomic_write_text(out / "detectors" / f"{slug(detector)}.html", _page(
            views, f"Detector {detector}", views.sections(detector=detector), views.figures(detector=detector),
            depth=1)))
    for protocol in views.protocols:
        pages.append(atomic_write_text(out / "protocols" / f"{slug(protocol)}.html", _page(
            views, f"Protocol {protocol}", views.sections(protocol=protocol), views.figures(protocol=protocol),
            depth=1)))
    return pages


def _page(views: Views, title: str, sections: list[Section], figures: list[str], *, depth: int,
          navigation: bool = False) -> str:
    up = "../" * depth
    h = views.header
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{_e(title)}</title>",
             f"<style>{_STYLE}</style></head><body>",
             f"<nav><a href='{up}index.html'>leaderboard</a></nav><h1>{_e(title)}</h1>",
             f"<p class='meta'>failbench {_e(h['version'])} · matrix <code>{_e(h['matrix'])}</code> · config hash "
             f"<code>{_e(h['config_hash'])}</code> · published {_e(h['date'])}</p>"]
    if h.get("plugins"):
        parts.append("<p class='meta'>plugins: " + ", ".join(f"<code>{_e(name)}</code> {_e(version)}"
                                                          for name, version in h["plugins"].items()) + "</p>")
    if navigation:
        parts.append(_links("Detectors", "detectors", views.detectors))
        parts.append(_links("Protocols", "protocols", views.protocols))
    for section in sections:
        parts.append(f"<h2>{_e(section.title)}</h2>")
        parts.append(section.html())
        if section.note:
            parts.append(f"<p class='note'>{_e(section.note)}</p>")
    if figures:
        parts.append("<h2>Figures</h2>")
        parts += [f"<figure><img src='{up}report/{_e(name)}' alt='{_e(name)}'><figcaption>{_e(name)}</figcaption>"
                  f"</figure>" for name in figures]
    if navigation and h.get("notes"):  # the long notes last, as in README.md
        parts.append(f"<h2>Notes</h2><section class='notes'>"
                     f"{MarkdownIt('commonmark').enable('table').render(h['notes'])}</section>")
    parts.append(SORT_SCRIPT)
    parts.append("</body></html>")
    return "\n".join(parts)


def _links(title: str, folder: str, names: list[str]) -> str:
    items = " ".join(f"<a href='{folder}/{slug(name)}.html'>{_e(name)}</a>" for name in names)
    return f"<p><strong>{title}:</strong> {items}</p>"


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)
