"""The study runner: validate a config, run its kind (or its sweep), write the results.

>>> from hybriddesign import run_study
>>> run = run_study("studies/quickstart.toml")          # doctest: +SKIP
>>> run.metrics, run.path                                # doctest: +SKIP

Bad input raises :class:`~hybriddesign.studies.config.ConfigError` before anything
is written; a study that fails raises :class:`RunError` and leaves no run folder.
"""

from __future__ import annotations

import contextlib
import json
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping

from rich.console import Console

import hybriddesign
from hybriddesign.models.params import implausible_values
from hybriddesign.studies import config as cfg
from hybriddesign.studies.registry import RunContext, StudyResult
from hybriddesign.studies.results import keep_file, plain_metrics, writable_problem, write_run

if TYPE_CHECKING:  # the sweep machinery and the progress bars are imported by a run that uses them
    from rich.progress import Progress

VERSIONED = ("casadi", "numpy", "scipy", "pandas", "pydantic", "osqp", "cvxpy", "matplotlib", "dask", "distributed")


class RunError(Exception):
    """A study that was valid but failed while running (exit code 1 in the CLI)."""


class ConsoleContext(RunContext):
    """The runner's context: progress and log lines on ``console`` unless quiet.

    On a terminal, nested ``progress`` loops share one live display (one bar per
    loop); elsewhere (a log file, a pipe) each loop prints plain lines at every
    tenth of its items. :meth:`notice` lines are printed even when quiet.
    """

    def __init__(self, quiet: bool = True, console: Console | None = None) -> None:
        super().__init__(quiet)
        self.console = console or Console(stderr=True)
        self._bars: Progress | None = None
        self._depth = 0

    def progress(self, items: Iterable[Any], total: int | None = None, description: str = "") -> Iterator[Any]:
        if self.quiet:
            yield from items
            return
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        if not self.console.is_terminal:
            yield from self._lines(items, total, description or "working")
            return
        with self._live() as bars:
            task = bars.add_task(description or "working", total=total)
            try:
                for item in items:
                    yield item
                    bars.advance(task)
            finally:
                bars.remove_task(task)

    def _lines(self, items: Iterable[Any], total: int | None, description: str) -> Iterator[Any]:
        """Plain progress lines: ``description: done/total (elapsed)`` at each tenth and at the end."""
        start, shown = time.perf_counter(), 0
        for done, item in enumerate(items, 1):
            yield item
            tenth = done * 10 // total if total else 0
            if tenth > shown or done == total:
                shown = tenth
                self._print(f"{description}: {done}/{total} ({time.perf_counter() - start:.1f} s)")

    def _print(self, message: str) -> None:
        self.console.print(message, markup=False, highlight=False, soft_wrap=True)

    def notice(self, message: str) -> None:
        """A line for the run log that is printed even when quiet (an option that has no effect)."""
        super().log(message)
        self._print(message)

    @contextlib.contextmanager
    def _live(self) -> Iterator[Progress]:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        if self._bars is None:
            self._bars = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                  TimeElapsedColumn(), TimeRemainingColumn(), console=self.console, transient=True)
            self._bars.start()
        self._depth += 1
        try:
            yield self._bars
        finally:
            self._depth -= 1
            if self._depth == 0:
                self._bars.stop()
                self._bars = None

    def log(self, message: str) -> None:
        super().log(message)
        if not self.quiet:
            self._print(message)


@dataclass
class Run:
    """A finished run: its config, headline metrics, tables, figures and folder."""

    config: cfg.StudyConfig
    metrics: dict[str, Any]
    tables: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    path: Path | None = None
    manifest: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in list(self.metrics.items())[:6])
        return f"Run({self.config.study.name!r}, path={str(self.path)!r}, metrics: {shown})"


def run_study(
    source: str | Path | Mapping[str, Any],
    out: str | Path | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = True,
    *,
    executor: str | None = None,
    console: Console | None = None,
) -> Run:
    """Validate and run a study config (a TOML path or a mapping) and write its run folder.

    Parameters
    ----------
    source : path of a study TOML file, or the same content as a mapping
    out : parent of the ``<study-name>/`` result folders (default ``./results``)
    jobs : number of processes for a sweep (``> 1`` uses a process pool); without a sweep, the
        workers of a kind registered with ``uses_jobs`` (the sizing search threads)
    scheduler : address of a Dask scheduler (``tcp://host:port``) for a sweep
    quiet : no progress bars or log lines
    executor : ``"local"``, ``"process"`` or ``"dask"``, overriding the config's choice

    A parameter outside its plausible range (``hybriddesign/data/plausibility.toml``) is
    run, with a warning on the console and in the report's notes.

    Raises ``ConfigError`` (nothing written) or ``RunError`` (no folder left behind).
    ``out`` is checked before the study runs. A sweep keeps its finished points in
    ``out/<name>/.sweep-<hash>.jsonl`` until its run folder is written, so that an
    interrupted sweep (Ctrl-C) resumes when run again with the same config.
    """
    start = time.perf_counter()
    with implausible_values() as loaded:
        config = cfg.load(source)
    file = config.file
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise cfg.ConfigError(file, "--jobs", f"{jobs!r}: expected a positive integer")
    if scheduler is not None and "://" not in scheduler:
        raise cfg.ConfigError(file, "--scheduler", f"{scheduler!r}: expected an address such as tcp://host:8786")
    if executor is not None and executor not in ("local", "process", "dask"):
        raise cfg.ConfigError(file, "executor", f"{executor!r}: expected 'local', 'process' or 'dask'")
    root = Path(out) if out is not None else Path("results")
    problem = writable_problem(root)
    if problem:
        raise cfg.ConfigError(file, "--out", f"{root}: {problem}")
    ctx = ConsoleContext(quiet=quiet, console=console)
    ctx.jobs = jobs if config.sweep is None and config.spec.uses_jobs else None  # the kind's own workers
    unused = [flag for flag, value in (("--jobs", None if ctx.jobs else jobs), ("--scheduler", scheduler))
              if value is not None]
    if unused and config.sweep is None:
        ctx.notice(f"{file}: {' and '.join(unused)} ignored: the study has no [sweep] (they spread sweep points "
                   "over processes or a cluster)")
    ctx.timings["validate"] = time.perf_counter() - start
    resolved = config.resolved()
    keep = keep_file(root, resolved) if config.sweep is not None else None
    with ctx.stage("run"), implausible_values() as ran:
        result = _execute(config, ctx, executor, jobs, scheduler, keep)
    for warning in dict.fromkeys([*loaded, *ran]):  # console (even quiet) and the report's notes
        ctx.notice(f"{file}: warning: {warning}")
        result.notes.append(f"warning: {warning}")
    try:
        metrics = plain_metrics(result.metrics)
    except TypeError as exc:
        raise RunError(f"study {config.study.name!r} ({config.study.kind}) returned a bad metric: {exc}") from None
    manifest = manifest_for(config, ctx, executor, jobs, scheduler)
    try:
        path = write_run(root, resolved, result, manifest)
    except OSError as exc:
        raise RunError(f"cannot write the run folder under {root}: {exc.strerror or exc}") from None
    if keep is not None:
        keep.unlink(missing_ok=True)
    written = json.loads((path / "manifest.json").read_text())
    return Run(config, metrics, dict(result.tables), dict(result.figures), list(result.notes), path, written)


def _execute(config: cfg.StudyConfig, ctx: ConsoleContext, executor: str | None, jobs: int | None,
             scheduler: str | None, keep: Path | None) -> StudyResult:
    study = config.study
    try:
        if config.sweep is not None:
            from hybriddesign.studies.sweep import run_sweep

            return run_sweep(config, ctx, executor, jobs, scheduler, keep)
        result = config.spec.function(study, ctx)
    except (KeyboardInterrupt, RunError):
        raise
    except Exception as exc:
        raise RunError(f"study {study.name!r} ({study.kind}) failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(result, StudyResult):
        raise RunError(f"study kind {study.kind!r} returned {type(result).__name__}: expected a StudyResult")
    return result


def manifest_for(config: cfg.StudyConfig, ctx: RunContext, executor: str | None, jobs: int | None, scheduler: str | None) -> dict[str, Any]:
    """Provenance of a run: versions, git commit, seeds, solver settings, executor, timings."""
    study = config.study
    sweep = config.sweep.settings.model_dump() if config.sweep is not None else None
    if sweep is not None:
        sweep.update({k: v for k, v in (("executor", executor), ("jobs", jobs), ("scheduler", scheduler)) if v})
    return {
        "package": "hybriddesign",
        "version": hybriddesign.__version__,
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": {name: _version(name) for name in VERSIONED},
        "study": study.name,
        "kind": study.kind,
        "config_file": config.file,
        "seeds": {"study": study.seed},
        "solver_settings": dict(ctx.solver_settings),
        "provenance": dict(ctx.provenance),
        "sweep": sweep,
        "argv": sys.argv if Path(sys.argv[0]).name in ("hybriddesign", "__main__.py") else None,
        "wall_times_s": dict(ctx.timings),
        "log": list(ctx.messages),
    }


def git_commit() -> str | None:
    """The commit of the package's git checkout (``+dirty`` if modified), if any."""
    root = Path(hybriddesign.__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None
