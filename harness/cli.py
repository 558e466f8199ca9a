"""The `failbench` command line: a thin layer, each command parses arguments and calls one library function."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Optional, TypeVar

import typer
from rich.console import Console
from rich.progress import track
from rich.table import Table

import harness

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="failbench: benchmark harness for predicting failures of robot policies.")
console = Console()
_Item = TypeVar("_Item")


def _progress(items: Iterable[_Item], description: str = "working") -> Iterable[_Item]:
    return track(items, description=description, console=console, transient=False)


def _version(value: bool) -> None:
    if value:
        console.print(f"failbench {harness.__version__}")
        raise typer.Exit()


@app.callback()
def main(version: Annotated[Optional[bool], typer.Option(
        "--version", callback=_version, is_eager=True, help="Show the version and exit.")] = None) -> None:
    """failbench: benchmark harness for predicting failures of robot policies."""


@app.command("list")
def list_plugins(
    kind: Annotated[Optional[str], typer.Argument(help="detectors, envs or policies (default: all)")] = None,
) -> None:
    """Show registered plugins with their status, requirements and source."""
    from harness.registry import KINDS, default_registry

    registry = default_registry()
    if kind is not None and kind not in KINDS:
        raise typer.BadParameter(f"kind must be one of {', '.join(KINDS)}", param_hint="KIND")
    for shown in [kind] if kind else KINDS:
        table = Table(title=shown, title_justify="left", expand=False)
        for column in ("id", "status", "requires", "source", "summary"):
            table.add_column(column, overflow="fold")
        entries = registry.entries(shown)
        for entry in entries:
            requires = ", ".join(entry.spec.requires + tuple(f"pkg:{d}" for d in entry.spec.dependencies))
            status = entry.status if not entry.conflicts else f"conflict: also from {'; '.join(entry.conflicts)}"
            if entry.error:
                status = f"broken: {entry.error}"
            table.add_row(entry.id, status, requires or "-", entry.source, entry.spec.summary)
        if not entries:
            table.add_row("(none registered)", "", "", "", "")
        console.print(table)
    broken = [b for b in registry.broken() if kind is None or b.kind in (None, kind)]
    if broken:
        table = Table(title="broken plugins", title_justify="left")
        table.add_column("source", overflow="fold")
        table.add_column("error", overflow="fold")
        for plugin in broken:
            table.add_row(plugin.source, plugin.error)
        console.print(table)


@app.command()
def inspect(store: Annotated[Path, typer.Argument(help="A RolloutStore directory.")]) -> None:
    """Summarise a rollout store: episodes and success rate per source, dimensions, failure modes."""
    from harness.data import STEP_FIELDS, RolloutStore
    from harness.data.summary import summarize

    summaries = summarize(RolloutStore(store).read())
    table = Table(title=f"{store}: {sum(s.episodes for s in summaries)} episodes", title_justify="left")
    for column in ("policy", "env", "domain", "episodes", "success", "mean T", "failure modes"):
        table.add_column(column, overflow="fold")
    for s in summaries:
        modes = ", ".join(f"{mode} {n}" for mode, n in s.failure_modes.items()) or "-"
        table.add_row(s.policy, s.env, s.domain, str(s.episodes), f"{s.success_rate:.0%}", f"{s.mean_length:.1f}",
                      modes)
    console.print(table)
    fields = [name for name in STEP_FIELDS if any(name in s.shapes for s in summaries)]
    dims = Table(title="per-step dimensions", title_justify="left")
    for column in ("policy", "env", *fields):
        dims.add_column(column, overflow="fold")
    for s in summaries:
        dims.add_row(s.policy, s.env, *("x".join(map(str, s.shapes[f])) if f in s.shapes else "-" for f in fields))
    console.print(dims)


@app.command("import-lerobot")
def import_lerobot_command(
    source: Annotated[Path, typer.Argument(help="A LeRobotDataset v3.0 folder.")],
    out: Annotated[Path, typer.Option("--out", help="RolloutStore to append to (created if missing).")],
    repo_id: Annotated[Optional[str], typer.Option(help="Dataset id; default: the folder name.")] = None,
    policy: Annotated[str, typer.Option(help="Policy name for episodes without failbench metadata.")] = "lerobot",
    env: Annotated[Optional[str], typer.Option(help="Env name for such episodes.")] = None,
    domain: Annotated[str, typer.Option(help="Domain for such episodes.")] = "real",
    feature: Annotated[Optional[list[str]], typer.Option(
        help="Map a failbench field to a dataset feature, FIELD=FEATURE (repeatable).")] = None,
) -> None:
    """Append the episodes of a LeRobot dataset to a rollout store (episodes already there are skipped)."""
    from harness.data import RolloutStore
    from harness.data.lerobot_format import import_lerobot

    mapping = dict(_parse_mapping(item) for item in feature or [])
    rollouts = import_lerobot(source, repo_id=repo_id, policy=policy, env=env, domain=domain,
                              feature_names=mapping, progress=lambda items: _progress(items, "reading episodes"))
    store = RolloutStore(out, create=True)
    new = [rollout for rollout in rollouts if rollout.episode_id not in store]
    for rollout in _progress(new, "appending"):
        store.append(rollout)
    console.print(f"imported {len(new)} episode(s) into {out} ({len(rollouts) - len(new)} already there)")


def _parse_mapping(item: str) -> tuple[str, str]:
    field, separator, feature = item.partition("=")
    if not separator or not field or not feature:
        raise typer.BadParameter(f"expected FIELD=FEATURE, got {item!r}", param_hint="--feature")
    return field, feature


@app.command("export-lerobot")
def export_lerobot_command(
    store: Annotated[Path, typer.Argument(help="A RolloutStore directory.")],
    out: Annotated[Path, typer.Option("--out", help="New folder for the LeRobot dataset.")],
    repo_id: Annotated[str, typer.Option(help="Dataset id recorded in the dataset.")] = "failbench/rollouts",
    fps: Annotated[int, typer.Option(help="Control frequency recorded in the dataset.")] = 20,
    policy: Annotated[Optional[str], typer.Option(help="Export only this policy's episodes.")] = None,
    env: Annotated[Optional[str], typer.Option(help="Export only this env's episodes.")] = None,
) -> None:
    """Export (some of) a rollout store as a LeRobotDataset v3.0."""
    from harness.data import RolloutStore
    from harness.data.lerobot_format import export_lerobot

    filters = {key: value for key, value in {"policy": policy, "env": env}.items() if value is not None}
    rollouts = RolloutStore(store).read(**filters)
    path = export_lerobot(rollouts, out, repo_id=repo_id, fps=fps,
                          progress=lambda items: _progress(items, "exporting"))
    console.print(f"exported {len(rollouts)} episode(s) to {path}")


@app.command()
def demo(out: Annotated[Path, typer.Option(help="Folder for the demo's outputs.")] = Path("runs/demo")) -> None:
    """The quickstart: synthetic rollouts -> store -> LeRobot dataset -> back; Tri-Info signals and figures."""
    from harness.demo import run_demo

    result = run_demo(out, progress=_progress)
    inspect(result.store)
    list_plugins(None)
    verdict = "[green]identical[/green]" if result.round_trip_ok else "[red]DIFFERENT[/red]"
    table = Table(title="tri-info, in-domain (train / calibration / test = 50 / 25 / 25%, alpha = 0.1)",
                  title_justify="left")
    for column in ("policy", "test", "AUC [95% CI]", "BA@0.5", "BA@1.0", "TPR", "TNR", "det. time", "diagnosis"):
        table.add_column(column)
    for row in result.evaluations:
        low, high = row["auc_ci"]
        table.add_row(str(row["policy"]), str(row["test episodes"]), f"{row['auc']:.2f} [{low:.2f}, {high:.2f}]",
                      f"{row['ba_vs_progress']['0.5']:.2f}", f"{row['ba_vs_progress']['1.0']:.2f}",
                      f"{row['tpr']:.2f}", f"{row['tnr']:.2f}", f"{row['detection_time']:.2f}",
                      f"{row['diagnosis accuracy']:.0%}")
    console.print(table)
    figures = "\n".join(f"  {path}" for path in result.figures)
    console.print(f"store: {result.store} ({result.episodes} episodes, {result.appended} written this run)\n"
                  f"LeRobot dataset: {result.lerobot_dataset}\nround trip store -> LeRobot -> store: {verdict}\n"
                  f"figures:\n{figures}")
    if not result.round_trip_ok:
        raise typer.Exit(code=1)


def run() -> None:
    """Console-script entry point with readable errors instead of tracebacks for failbench's own errors."""
    from harness.errors import FailbenchDataError, FailbenchError

    try:
        app()
    except (FailbenchError, FailbenchDataError, FileExistsError) as error:
        console.print(f"[red]error:[/red] {error}")
        raise SystemExit(2) from None
