"""The `failbench` command line: a thin layer, each command parses arguments and calls one library function."""

from __future__ import annotations

import functools
import json
import signal
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Annotated, Any, Optional, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

import harness
from harness.errors import ConfigurationError, FailbenchError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="failbench: benchmark harness for predicting failures of robot policies.")
console = Console()
_Item = TypeVar("_Item")
_Command = TypeVar("_Command", bound=Callable[..., Any])

#: What a command reports as one red line and exit status 2 instead of a traceback: failbench's own errors
#: (each names the file, episode, field or option at fault) and a path that must, or must not, exist.
USER_ERRORS = (FailbenchError, FileExistsError, FileNotFoundError)


def _user_errors_exit_2(command: _Command) -> _Command:
    """The CLI's one error handler: ``command``, with :data:`USER_ERRORS` printed as ``error: ...`` and exit 2."""
    @functools.wraps(command)
    def handled(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except USER_ERRORS as error:
            console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
            raise typer.Exit(2) from None

    return handled  # type: ignore[return-value]


def _command(group: typer.Typer, name: str | None = None) -> Callable[[_Command], _Command]:
    """Register a command of ``group`` behind the one error handler."""
    def register(command: _Command) -> _Command:
        group.command(name)(_user_errors_exit_2(command))
        return command

    return register


def _progress(items: Iterable[_Item], description: str = "working") -> Iterator[_Item]:
    """The :func:`_bar` over ``items`` (for the library's ``progress`` callbacks that wrap an iterable)."""
    with _bar() as bar:
        yield from bar.track(items, description=description)


def _bar(*fields: str, description_width: int = 0) -> Progress:
    """The commands' one progress-bar layout: description, bar, done/total, each of ``fields`` (task fields
    such as a loss or a rate), elapsed time."""
    return Progress(TextColumn(f"{{task.description:<{description_width}}}" if description_width
                               else "{task.description}"), BarColumn(), MofNCompleteColumn(),
                    *(TextColumn(f"{{task.fields[{name}]}}") for name in fields), TimeElapsedColumn(),
                    console=console)


def _version(value: bool) -> None:
    if value:
        console.print(f"failbench {harness.__version__}")
        raise typer.Exit()


@app.callback()
def main(version: Annotated[Optional[bool], typer.Option(
        "--version", callback=_version, is_eager=True, help="Show the version and exit.")] = None) -> None:
    """failbench: benchmark harness for predicting failures of robot policies."""


@_command(app, "list")
def list_plugins(
    kind: Annotated[Optional[str], typer.Argument(
        help="detectors, envs, policies or report_sections (default: all).")] = None,
    id_pattern: Annotated[Optional[str], typer.Option("--id", help="Only ids matching this glob, e.g. 'tri-info*' "
                                                                   "or 'maniskill:*'.")] = None,
) -> None:
    """Show registered plugins with their status, source (the package that registered them), summary and, on a
    terminal of 140 columns or more, requirements."""
    from fnmatch import fnmatchcase

    from harness.registry import KINDS, default_registry

    registry = default_registry()
    if kind is not None and kind not in KINDS:
        raise typer.BadParameter(f"kind must be one of {', '.join(KINDS)}", param_hint="KIND")
    for shown in [kind] if kind else KINDS:
        table = Table(title=shown, title_justify="left", expand=False)
        wide = console.width >= 140  # below that, requirements would wrap every row over several lines
        for column in ("id", "status", "source", "summary", *(["requires"] if wide else [])):
            table.add_column(column, overflow="fold")
        entries = [e for e in registry.entries(shown) if id_pattern is None or fnmatchcase(e.id, id_pattern)]
        for entry in entries:
            requires = ", ".join(entry.spec.requires + tuple(f"pkg:{d}" for d in entry.spec.dependencies))
            status = entry.status if not entry.conflicts else f"conflict: also from {'; '.join(entry.conflicts)}"
            if entry.error:
                status = f"broken: {entry.error}"
            source = " ".join(entry.distribution) if entry.distribution else entry.source
            cells = (entry.id, status, source, entry.spec.summary, *([requires or "-"] if wide else []))
            table.add_row(*map(escape, cells))
        if not entries:
            table.add_row("(none registered)" if id_pattern is None else f"(no id matches {id_pattern!r})",
                          *[""] * (len(table.columns) - 1))
        console.print(table)
    broken = [b for b in registry.broken() if kind is None or b.kind in (None, kind)]
    if broken:
        table = Table(title="broken plugins", title_justify="left")
        table.add_column("source", overflow="fold")
        table.add_column("error", overflow="fold")
        for plugin in broken:
            table.add_row(plugin.source, plugin.error)
        console.print(table)


@_command(app)
def inspect(store: Annotated[Path, typer.Argument(help="A RolloutStore directory.")]) -> None:
    """Summarise a rollout store: episodes and success rate per source, dimensions, failure modes, embeddings.

    "failed episodes by mode" counts the failed episodes by their labelled failure mode (an injected mode that
    took effect; "none" for natural failures, "unlabelled" where imported data name no mode); injected
    episodes that still succeeded are not in it.
    """
    from harness.data import STEP_FIELDS, RolloutStore
    from harness.data.summary import summarize

    summaries = summarize(RolloutStore(store).read())
    table = Table(title=f"{store}: {sum(s.episodes for s in summaries)} episodes", title_justify="left")
    for column in ("policy", "env", "domain", "episodes", "success", "mean T", "failed episodes by mode",
                   "embeddings"):
        table.add_column(column, overflow="fold")
    for s in summaries:
        modes = ", ".join(f"{mode} {n}" for mode, n in s.failure_modes.items()) or "-"
        table.add_row(escape(s.policy), escape(s.env), escape(s.domain), str(s.episodes), f"{s.success_rate:.0%}",
                      f"{s.mean_length:.1f}", modes, escape(" | ".join(s.embedding_rates)))
    console.print(table)
    fields = [name for name in STEP_FIELDS if any(name in s.shapes for s in summaries)]
    dims = Table(title="per-step dimensions", title_justify="left")
    for column in ("policy", "env", *fields):
        dims.add_column(column, overflow="fold")
    for s in summaries:
        shapes = ("x".join(map(str, s.shapes[f])) if f in s.shapes else "-" for f in fields)
        dims.add_row(escape(s.policy), escape(s.env), *shapes)
    console.print(dims)


@_command(app, "check")
def check_command(detector: Annotated[str, typer.Argument(help="A registered detector id.")],
                  seed: Annotated[int, typer.Option(help="Seed of the synthetic data and the fits.")] = 0) -> None:
    """Run the detector conformance suite (harness.testing.check_detector) and say what passed."""
    from harness.testing import check_detector

    try:
        passed = check_detector(detector, seed=seed)
    except AssertionError as error:
        console.print(f"[red]{escape(detector)} fails: {escape(str(error))}[/red]")
        raise typer.Exit(1) from None
    console.print(f"{escape(detector)} passes all {len(passed)} conformance checks: "
                  + ", ".join(name.removeprefix("check_") for name in passed))


store_app = typer.Typer(no_args_is_help=True, help="Look after a rollout store: find and set aside damaged files.")
app.add_typer(store_app, name="store")


@_command(store_app, "check")
def store_check_command(
    store: Annotated[Path, typer.Argument(help="A RolloutStore directory.")],
    repair: Annotated[bool, typer.Option(help="Move every damaged episode file into STORE/quarantine/ (kept, not "
                                              "deleted), so reading and appending go on.")] = False,
) -> None:
    """Read every episode file in full and name those that are damaged; exit 1 if any is left in place."""
    from harness.data import RolloutStore

    opened = RolloutStore(store)
    damaged = opened.check()
    for episode in damaged:
        console.print(escape(f"damaged: {episode.problem}"))
    if not damaged:
        console.print(escape(f"{store}: all {len(opened)} episode files read back whole"))
        return
    if not repair:
        console.print(escape(f"{len(damaged)} damaged episode file(s); rerun with --repair to move them into "
                             f"{store / 'quarantine'}"), style="red")
        raise typer.Exit(1)
    moved = opened.quarantine(damaged)
    console.print(escape(f"moved {len(moved)} damaged file(s) into {moved[0].parent}; {len(opened)} episodes "
                         f"remain, and collecting again records the moved episodes anew"))


@_command(app, "import-lerobot")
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


def _parse_mapping(item: str, option: str = "--feature", *, form: str = "FIELD=FEATURE",
                   json_values: bool = False) -> tuple[str, Any]:
    """``KEY=VALUE`` of a repeatable option; with ``json_values`` the value is parsed as JSON when it is JSON."""
    key, separator, value = item.partition("=")
    if not separator or not key or not value:
        raise typer.BadParameter(f"expected {form}, got {item!r}", param_hint=option)
    if json_values:
        try:
            return key, json.loads(value)
        except ValueError:
            return key, value
    return key, value


@_command(app, "export-lerobot")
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


@_command(app, "train-policy")
def train_policy_command(
    policy: Annotated[str, typer.Option(help="A policy whose plugin declares a trainer (lerobot-act, "
                                             "lerobot-diffusion).")],
    env: Annotated[list[str], typer.Option(help="Environment id whose scripted expert records the demonstrations; "
                                                "repeat it for a multitask policy trained on several.")],
    out: Annotated[Path, typer.Option("--out", help="New checkpoint folder.")],
    demos: Annotated[int, typer.Option(help="Successful expert demonstrations to record (per environment).")] = 50,
    steps: Annotated[int, typer.Option(help="Optimisation steps.")] = 2000,
    batch_size: Annotated[int, typer.Option(help="Samples per step.")] = 32,
    seed: Annotated[int, typer.Option(help="Seed of the demonstrations (first episode seed) and of training.")] = 0,
    obs_mode: Annotated[str, typer.Option(help="state (state + env_state) or rgb (state + camera).")] = "state",
    config: Annotated[Optional[list[str]], typer.Option(
        "--set", help="Override a LeRobot config field, KEY=VALUE with a JSON value (repeatable).")] = None,
    continue_from: Annotated[Optional[Path], typer.Option(
        help="Train this checkpoint --steps further (same policy, env, demos, demo noise, batch size, seed and --set) "
             "instead of starting from scratch.")] = None,
    reset_optimizer: Annotated[bool, typer.Option(
        help="With --continue-from: start a fresh optimizer instead of restoring the checkpoint's state.")] = False,
    demo_noise: Annotated[float, typer.Option(
        help="Standard deviation (normalised action units) of noise on the expert's executed actions while its "
             "commanded ones are recorded; 0 records clean demonstrations.")] = 0.0,
    demo_noise_steps: Annotated[float, typer.Option(
        help="Correlation time of that noise in steps (1: independent per step).")] = 1.0,
    ema_decay: Annotated[Optional[float], typer.Option(
        help="Save the exponential moving average of the weights with this decay per step (e.g. 0.999) "
             "instead of the last step's weights.")] = None,
) -> None:
    """Record expert demonstrations as a LeRobot dataset, train a LeRobot policy on them, save a checkpoint."""
    from harness import train_policy

    signal.signal(signal.SIGTERM, _exit_on_terminate)  # so that a stopped training removes its staging folder

    overrides = dict(_parse_mapping(item, "--set", form="KEY=VALUE", json_values=True) for item in config or [])
    if reset_optimizer and continue_from is None:
        raise typer.BadParameter("--reset-optimizer needs --continue-from", param_hint="--reset-optimizer")
    options: dict[str, Any] = {} if continue_from is None else {"continue_from": continue_from,
                                                                "reset_optimizer": reset_optimizer}
    if demo_noise < 0 or demo_noise_steps < 1:
        raise typer.BadParameter("--demo-noise must be >= 0 and --demo-noise-steps >= 1", param_hint="--demo-noise")
    if demo_noise > 0:
        options["demo_noise"] = {"std": demo_noise, "correlation_steps": demo_noise_steps}
    if ema_decay is not None:
        options["ema_decay"] = ema_decay
    with _bar("loss") as bar:
        tasks = {"demos": bar.add_task("recording demos", total=demos * len(env), loss=""),
                 "train": bar.add_task("training", total=steps, loss="")}

        def report(stage: str, done: int, total: int, loss: float | None) -> None:
            bar.update(tasks[stage], completed=done, total=total, loss="" if loss is None else f"loss {loss:.4f}")

        info = train_policy(policy, env[0] if len(env) == 1 else env, out, demos=demos, steps=steps,
                            batch_size=batch_size, seed=seed, obs_mode=obs_mode, overrides=overrides,
                            progress=report, **options)
    console.print(f"{policy} trained on {info.demos} demos ({info.demo_frames} frames) of {', '.join(env)} for "
                  f"{info.steps} steps, final loss {info.final_loss:.4f} -> {out}")


@_command(app, "collect")
def collect_command(
    env: Annotated[str, typer.Option(help="Environment id, e.g. maniskill:PickCube-v1.")],
    policy: Annotated[str, typer.Option(help="POLICY or POLICY:CHECKPOINT, e.g. scripted or lerobot-act:ckpt/.")],
    episodes: Annotated[int, typer.Option(help="Episodes (seeds) per injection mode.")],
    out: Annotated[Path, typer.Option("--out", help="RolloutStore to append to (created if missing).")],
    inject: Annotated[str, typer.Option(help="Injection modes, comma-separated; '+' joins injections applied "
                                             "together (drop+obs_noise).")] = "none",
    workers: Annotated[int, typer.Option(help="Parallel worker processes (or Ray tasks in flight).")] = 2,
    executor: Annotated[str, typer.Option(help="local (worker processes) or ray.")] = "local",
    address: Annotated[Optional[str], typer.Option(help="Ray cluster address (ray only; default: a new local "
                                                        "cluster).")] = None,
    seed: Annotated[int, typer.Option(help="First episode seed.")] = 0,
    option: Annotated[Optional[list[str]], typer.Option(
        help="Policy option KEY=VALUE with a JSON value, e.g. noise=0.3 or samples=16 (repeatable).")] = None,
    name: Annotated[Optional[str], typer.Option(help="Policy name recorded in rollouts (default from the "
                                                     "policy, checkpoint and options).")] = None,
    obs_mode: Annotated[str, typer.Option(help="Env observations: state or rgb.")] = "state",
    full_length: Annotated[bool, typer.Option(
        "--full-length", help="Run every episode to the task's step limit instead of ending it at success; "
                              "the label is then whether the task succeeded at any step.")] = False,
    timeout: Annotated[float, typer.Option(help="Seconds per episode before its worker is killed.")] = 300.0,
    max_steps: Annotated[Optional[int], typer.Option(
        help="Step limit of every episode (default: the task's own, shown by `failbench list envs`).",
        min=1)] = None,
) -> None:
    """Collect rollouts in parallel into a store; rerun the same command to resume (no duplicates, no gaps)."""
    from harness.collect.collector import PolicyRef, collect

    options = dict(_parse_mapping(item, "--option", form="KEY=VALUE", json_values=True) for item in option or [])
    ref = PolicyRef.parse(policy, options, name=name)
    with _bar("rate") as bar:
        task = bar.add_task(escape(f"{ref.name} on {env}"), total=None, rate="")

        def report(state) -> None:
            rate = f"success {state.success_rate:.0%}" if state.done > state.errored else ""
            errors = f", {state.errored} errored" if state.errored else ""
            bar.update(task, completed=state.done, total=state.total,
                       rate=f"{rate} {state.steps_per_s:.0f} steps/s{errors}")

        summary = collect(env, ref, out, episodes=episodes, inject=inject.split(","), seed=seed, workers=workers,
                          executor=executor, address=address, timeout_s=timeout,
                          env_options={"obs_mode": obs_mode, "terminate_on_success": not full_length,
                                       **({"max_steps": max_steps} if max_steps else {})},
                          progress=report)
    console.print(escape(str(summary)))
    if summary.errors.errored:
        raise typer.Exit(code=1)


@_command(app, "run")
def run_command(
    matrix: Annotated[Path, typer.Argument(help="A protocol matrix TOML file.")],
    out: Annotated[Path, typer.Option(help="Run directory (resumes if it exists).")],
    executor: Annotated[str, typer.Option(help="Where cells run: 'local' worker processes or 'ray' tasks.")] = "local",
    workers: Annotated[int, typer.Option(help="Cells run at once (worker processes, or Ray tasks in flight).")] = 1,
    address: Annotated[str | None, typer.Option(help="Ray cluster address (ray executor only; default: a new "
                                                     "local cluster).")] = None,
    rerun: Annotated[Optional[list[str]], typer.Option(
        help="Run this detector's finished cells again (an id or a variant label; repeatable; 'all' for every "
             "cell). Cells of changed plugin code rerun without it.")] = None,
    cell_timeout: Annotated[Optional[float], typer.Option(
        help="Seconds a cell may run before it is cancelled and recorded as an error (ray executor only; "
             "default: no limit).")] = None,
) -> None:
    """Run every unfinished cell of a protocol matrix: protocol x detector x parameters x seed.

    A cell is keyed by its configuration, its episodes and the code behind it (the detector plugin's
    distribution, version and source, and failbench's), so a changed plugin reruns its cells only.
    """
    from harness.protocols import EXECUTORS, MatrixError, load_matrix, run_matrix
    from harness.report.terminal import cells_table, first_errors
    from harness.results import CellResult, Status

    parsed = load_matrix(matrix)
    if executor not in EXECUTORS:
        raise MatrixError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    with _bar() as bar:
        task = bar.add_task("cells", total=None)

        ran: list[CellResult] = []

        def report(done: int, total: int, result: CellResult) -> None:
            ran.append(result)
            bar.update(task, completed=done, total=total,
                       description=escape(f"{result.protocol} / {result.detector} / seed {result.seed}: "
                                          f"{result.status.value}"))

        summary = run_matrix(parsed, out, executor=executor, workers=workers, address=address, rerun=rerun or (),
                             cell_timeout_s=cell_timeout, progress=report)
    if ran:
        console.print(cells_table(ran))
    console.print(f"{summary.total} cells: {summary.skipped} already finished, ran "
                  f"{sum(summary.counts.values())} ({', '.join(f'{n} {s}' for s, n in sorted(summary.counts.items()))})"
                  f" in {summary.wall_s:.1f} s -> {out}")
    errored = [result for result in ran if result.status == Status.ERROR]
    if errored:
        console.print(escape(first_errors(errored, out)), style="red")
        raise typer.Exit(code=1)


@_command(app, "report")
def report_command(
    run_dir: Annotated[Path, typer.Argument(help="The --out folder of `failbench run`.")],
    out: Annotated[Optional[Path], typer.Option(help="Report folder (default RUN_DIR/report).")] = None,
    store_figures: Annotated[bool, typer.Option(
        help="Let report sections draw figures that read the stores' episodes (slow), such as Tri-Info's "
             "metric correlation per store.")] = True,
) -> None:
    """Tables (CSV) and figures (PNG) of a run: BA curves, AUC, alpha, calibration, floors, latency, modes, and
    the sections of the plugins whose detectors ran (Tri-Info's ablations and sweeps)."""
    from harness.report import write_report
    from harness.report.terminal import headline_tables

    report = write_report(run_dir, out, store_figures=store_figures, progress=_progress)
    folder = out or run_dir / "report"
    for table in headline_tables(report.tables):
        console.print(table)
    empty = f" (no rows, not written: {', '.join(report.files['empty'])})" if report.files["empty"] else ""
    console.print(f"{len(report.files['csv'])} tables{empty} and {len(report.files['png'])} figures -> {folder}")


@_command(app, "publish")
def publish_command(
    sources: Annotated[list[Path], typer.Argument(help="The --out folder of `failbench run`, or published "
                                                       "leaderboard folders to merge into one.")],
    out: Annotated[Path, typer.Option(help="Leaderboard folder, e.g. leaderboards/NAME.")],
    name: Annotated[Optional[str], typer.Option(help="Title of the leaderboard (default: the folder name).")] = None,
    notes: Annotated[Optional[Path], typer.Option(help="Markdown placed last, under Notes: how the data was made, "
                                                       "the commands, a discussion.", exists=True,
                                                  dir_okay=False)] = None,
) -> None:
    """Publish a run as a leaderboard (Markdown, CSV, JSON and a static HTML site with no network assets), or
    merge published leaderboards (suites run apart) into one, ranked over all of them."""
    from harness.leaderboard import merge, publish
    from harness.leaderboard.boards import is_board

    boards = [is_board(source) for source in sources]
    if all(boards):
        published = merge(sources, out, name=name, notes=notes)
        what = f"{len(sources)} boards merged"
    elif len(sources) == 1:
        published = publish(sources[0], out, name=name, notes=notes)
        what = "published"
    else:
        runs = [str(source) for source, board in zip(sources, boards) if not board]
        raise ConfigurationError(f"publish takes one run folder, or published leaderboard folders to merge; "
                                 f"{', '.join(runs)} {'is' if len(runs) == 1 else 'are'} not published boards "
                                 f"(no leaderboard.json)")
    console.print(f"leaderboard ({what}) -> {out}/README.md, {len(published.pages)} HTML pages ({out}/index.html)")


@_command(app, "dashboard")
def dashboard_command(
    run_dir: Annotated[Path, typer.Argument(help="The --out folder of `failbench run`.")],
    episode: Annotated[Optional[str], typer.Option(help="Episode id (a test episode of the chosen cell).")] = None,
    detector: Annotated[Optional[str], typer.Option(help="Detector label (default: one with signals).")] = None,
    protocol: Annotated[Optional[str], typer.Option(help="Protocol name.")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Split seed.")] = None,
    alpha: Annotated[Optional[float], typer.Option(help="Which calibrated alpha's threshold to draw.")] = None,
    gallery: Annotated[int, typer.Option(help="Also a gallery of this many test rollouts (0: none).")] = 0,
    out: Annotated[Optional[Path], typer.Option(help="Folder (default RUN_DIR/dashboard).")] = None,
) -> None:
    """Signals, fused P(failure) against theta(t), the alarm and the diagnosed and injected modes of a rollout."""
    from harness.report.dashboard import episode_view, write_dashboard, write_gallery

    folder = out or run_dir / "dashboard"
    view = episode_view(run_dir, episode, detector=detector, protocol=protocol, seed=seed, alpha=alpha)
    png, page = write_dashboard(view, folder)
    console.print(f"{view.episode_id}: {png} and {page}")
    if gallery:
        png, page = write_gallery(run_dir, folder, count=gallery, detector=detector, protocol=protocol,
                                  seed=seed, alpha=alpha)
        console.print(f"gallery of {gallery}: {png} and {page}")


@_command(app)
def demo(out: Annotated[Path, typer.Option(help="Folder for the demo's outputs.")] = Path("runs/demo")) -> None:
    """The quickstart: train a tiny ACT, collect rollouts, run a mini matrix, publish a leaderboard page."""
    from harness.demo import MINIATURE, run_demo

    with _bar(description_width=24) as bar:
        stages: dict[str, Any] = {}

        def report(stage: str, done: int, total: int | None) -> None:
            if stage not in stages:
                stages[stage] = bar.add_task(stage, total=total)
            bar.update(stages[stage], completed=done, total=total)

        result = run_demo(out, progress=report)
    table = Table(title="Ranking per protocol kind (quickstart, seed 0): AUC [95% interval]", title_justify="left")
    shown = result.ranking[["kind", "rank", "detector", "AUC [95%]", "test rollouts"]]  # one seed, one cell each
    for column in shown.columns:
        table.add_column(str(column))
    for row in shown.astype("string").fillna("").itertuples(index=False):
        table.add_row(*map(escape, row))
    console.print(table)
    console.print(f"[bold]This is {MINIATURE}.[/bold]")
    collected = "\n".join(f"  {name}: {summary}" for name, summary in result.collected.items())
    verdict = "[green]identical[/green]" if result.round_trip_ok else "[red]DIFFERENT[/red]"
    cells = ", ".join(f"{n} {status}" for status, n in sorted(result.cells.items()))
    console.print(f"policy checkpoint: {result.checkpoint}\nstore: {result.store}\n{collected}\n"
                  f"round trip store -> LeRobot -> store: {verdict}\nmatrix cells: {cells} -> {result.run_dir}\n"
                  f"dashboards: {result.gallery}\n[bold]leaderboard: {result.leaderboard.resolve().as_uri()}[/bold]")
    if not result.round_trip_ok:
        raise typer.Exit(code=1)


def _exit_on_terminate(signum: int, frame: object) -> None:
    """Turn SIGTERM into ``SystemExit(128 + signum)``, which runs the clean-up that a plain kill skips."""
    raise SystemExit(128 + signum)


def run() -> None:
    """Console-script entry point (every command reports failbench's own errors through one handler)."""
    app()
