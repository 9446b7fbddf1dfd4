"""User-facing edges: one-line errors and exit codes, interrupts, damaged run folders, flags, reports."""

from __future__ import annotations

import inspect
import io
import json
import os
import signal
import subprocess
import sys
import types

import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from rich.console import Console

import hybriddesign
from hybriddesign import cli
from hybriddesign.cli import main
from hybriddesign.report import document
from hybriddesign.report.plots import STYLE, fit_titles, has_data, new_figure, save_figure
from hybriddesign.studies import results
from hybriddesign.studies.registry import StudyResult
from hybriddesign.studies.runner import ConsoleContext

from test_cli import GOOD, study  # noqa: F401  (study is a fixture)
from test_config import KIND, widget  # noqa: F401  (widget is a fixture)

def one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


@pytest.fixture
def run_folder(widget, study, tmp_path, capsys):
    main(["run", str(study(GOOD.replace("gain = 2.0", "gain = 2.0\nsamples = 20"))), "--out", str(tmp_path / "res"), "--quiet"])
    capsys.readouterr()
    return next((tmp_path / "res" / "cli").iterdir())


def test_an_unwritable_out_is_found_before_the_study_runs(widget, study, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    failing = study(GOOD + 'mode = "fail"\n')  # exit 2, not the run's 1: checked first
    assert main(["run", str(failing), "--out", str(blocker / "res")]) == 2
    assert one_line(capsys.readouterr().err) == f"{failing}: --out: {blocker / 'res'}: {blocker} is not a folder"


@pytest.mark.parametrize("signum, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_ctrl_c_and_sigterm_end_in_one_line(tmp_path, signum, code, word):
    """The command line as a terminal starts it: a suite run in the background (``&``, nohup, a CI
    runner) passes SIGINT on ignored, and Python then never raises KeyboardInterrupt for it."""
    script = ("import signal, sys, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
              "from hybriddesign import cli\n"
              "cli._validate = lambda *a: (print('ready', flush=True), time.sleep(600))\n"
              "sys.exit(cli.main(['validate', 'x.toml']))\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)  # a bound for a loaded machine, not a speed check
    finally:
        proc.kill()  # a child that missed the signal does not outlive the test
    assert proc.returncode == code and err == f"{word}\n"


def test_an_interrupt_says_what_was_kept_and_debug_shows_the_traceback(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        exc = KeyboardInterrupt()
        exc.add_note("3 of 6 sweep points kept in k.jsonl; run the same command again to resume")
        raise exc

    monkeypatch.setattr("hybriddesign.studies.runner.run_study", interrupted)
    assert main(["run", "x.toml"]) == 130
    assert one_line(capsys.readouterr().err) == \
        "interrupted; 3 of 6 sweep points kept in k.jsonl; run the same command again to resume"
    with pytest.raises(KeyboardInterrupt):
        main(["run", "x.toml", "--debug"])


def test_an_internal_error_is_one_line_unless_debug(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_validate", lambda *a: 1 / 0)
    assert main(["validate", "x.toml"]) == 1
    assert one_line(capsys.readouterr().err) == \
        "hybriddesign validate: internal error: ZeroDivisionError: division by zero (rerun with --debug for the traceback)"
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "validate", "x.toml"])


@pytest.mark.parametrize("name, text, expected", [
    ("metrics.json", "{not json", "damaged: Expecting property name enclosed in double quotes"),
    ("metrics.json", "[1, 2]", "damaged: expected a table of keys, got list"),
    ("manifest.json", '{"notes": "one"}', "damaged: 'notes' is not a list of text"),
    ("manifest.json", '{"wall_times_s": {"run": "long"}}', "damaged: 'wall_times_s' is not a table of seconds"),
    ("config.toml", "name = [", "damaged: "),
    ("tables/noise.csv", "", "damaged: No columns to parse from file"),
])
def test_a_damaged_run_folder_is_named_in_one_line(run_folder, capsys, name, text, expected):
    (run_folder / name).write_text(text)
    assert main(["report", str(run_folder)]) == 2
    assert one_line(capsys.readouterr().err).startswith(f"{run_folder / name}: {expected}")


def test_a_list_for_a_scalar_override_is_bad_input(widget, study, capsys):
    path = study(GOOD + "[overrides]\nwidget.mass_kg = [1.0, 2.0]\n")
    assert main(["validate", str(path)]) == 2
    assert one_line(capsys.readouterr().err) == \
        f"{path}: overrides.widget.mass_kg: [1.0, 2.0] has the wrong type: expected a number"


def test_jobs_and_scheduler_without_a_sweep_are_reported(widget, study, tmp_path, capsys):
    path = study()
    assert main(["run", str(path), "--out", str(tmp_path / "res"), "--quiet", "--jobs", "2"]) == 0
    assert capsys.readouterr().err == \
        f"{path}: --jobs ignored: the study has no [sweep] (they spread sweep points over processes or a cluster)\n"


def test_sweep_failures_are_printed_and_fail_the_run_unless_partial_is_allowed(widget, study, tmp_path, capsys):
    path = study(GOOD + '[sweep]\n"options.mode" = ["plain", "fail"]\n')
    assert main(["run", str(path), "--out", str(tmp_path / "res"), "--quiet"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"{path}: sweep point 1 (options.mode='fail') failed: RuntimeError: deliberate failure"
    assert err[1].startswith(f"{path}: 1 of 2 sweep points failed; see ") and "--allow-partial" in err[1]
    assert main(["run", str(path), "--out", str(tmp_path / "res"), "--quiet", "--allow-partial"]) == 0
    assert "accepted: --allow-partial" in capsys.readouterr().err


def test_validate_checks_every_sweep_point(widget, study, capsys):
    path = study(GOOD + '[sweep]\n"options.gain" = [1.0, -1.0, -2.0]\n')
    assert main(["validate", str(path)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"{path}: sweep point 1 (options.gain=-1.0): options.gain: -1.0 is out of range: expected > 0",
        f"{path}: sweep point 2 (options.gain=-2.0): options.gain: -2.0 is out of range: expected > 0",
        f"{path}: 2 of 3 sweep points are invalid"]


def test_report_says_when_a_table_is_cut(run_folder):
    md = (run_folder / "report.md").read_text()
    assert "First 12 of 20 rows; full table in `tables/noise.csv` and `tables/noise.parquet`." in md
    assert "First 12 of 20 rows; full table in <code>tables/noise.csv</code>." in (run_folder / "report.html").read_text()


def test_printed_metrics_drop_round_off_below_the_resolution():
    shown = document.format_metrics({"gen_a": 12.5, "bat_a": 6.2e-89, "lone_a": 3e-13, "t_s": 0.004, "tiny_s": 1e-9,
                                     "n": 3, "ok": True, "x": None})
    assert shown == {"gen_a": "12.5", "bat_a": "0", "lone_a": "0", "t_s": "0.004", "tiny_s": "1e-09",
                     "n": "3", "ok": "True", "x": ""}


def test_a_figure_without_data_is_not_written(tmp_path):
    empty, _ = new_figure(title="nothing")
    empty.axes[0].plot([], [])
    full, ax = new_figure()
    ax.bar(["a"], [1.0])
    assert not has_data(empty) and has_data(full)
    result = StudyResult({"m": 1.0}, figures={"empty": empty, "full": full})
    path = results.write_run(tmp_path, {"name": "f"}, result, {})
    assert sorted(p.name for p in (path / "figures").iterdir()) == ["full.png", "full.svg"]
    assert json.loads((path / "manifest.json").read_text())["notes"] == ["Figure `empty` not written: it has no data."]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o755), (0o077, 0o700), (0o002, 0o775)])
def test_run_folders_take_their_mode_from_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = results.write_run(tmp_path, {"name": "m"}, StudyResult({"m": 1.0}), {})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_a_title_wider_than_the_figure_is_wrapped():
    fig, _ = new_figure(title="A very long figure title that cannot fit on one line of a figure this narrow, "
                              "not even nearly, so it wraps", size_in=(4.0, 3.0))
    fit_titles(fig)
    title = fig._suptitle
    assert "\n" in title.get_text()
    assert title.get_window_extent(fig.canvas.get_renderer()).width <= fig.bbox.width


def test_version_and_one_line_usage_errors(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"hybriddesign {hybriddesign.__version__}\n"
    assert main(["catalogue", "engines", "--limit", "-1"]) == 2
    assert one_line(capsys.readouterr().err) == \
        "hybriddesign catalogue: argument --limit: -1: expected an integer >= 0 (see hybriddesign catalogue --help)"


def test_list_says_where_it_looked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(hybriddesign, "__file__", str(tmp_path / "site" / "hybriddesign" / "__init__.py"))
    assert main(["list"]) == 0
    captured = capsys.readouterr()
    assert one_line(captured.err) == (f"no studies folder (looked in {tmp_path / 'studies'} and {tmp_path / 'site' / 'studies'}); "
                                      "pass --studies DIR")
    assert "Study kinds" in captured.out
    assert main(["list", "--studies", "nowhere"]) == 2
    assert one_line(capsys.readouterr().err) == "--studies nowhere: no such folder"


def test_long_names_are_not_cut_when_piped(widget, study, tmp_path, capsys):
    long = "a_study_with_a_name_much_longer_than_eighty_columns_of_a_terminal_would_ever_show_in_one_cell.toml"
    study(name=long)
    assert main(["list", "--studies", str(tmp_path)]) == 0
    assert long in capsys.readouterr().out


@pytest.fixture
def catalogue(monkeypatch):
    engines = pd.DataFrame({"name": ["a", "b"], "mass_kg": [3.0, 1.0]})
    fake = types.ModuleType("hybriddesign.sizing.catalogue")
    fake.load_catalogue = lambda: types.SimpleNamespace(tables={"engines": engines})
    monkeypatch.setitem(sys.modules, "hybriddesign.sizing.catalogue", fake)


@pytest.mark.parametrize("query, expected", [
    ("mass < 2", "unknown column 'mass'; did you mean 'mass_kg'?"),
    ("mass_kg <", "not a valid query ("),
])
def test_catalogue_where_names_the_bad_token_and_the_columns(catalogue, capsys, query, expected):
    assert main(["catalogue", "engines", "--where", query]) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith(f"catalogue engines: --where {query!r}: {expected}") and err.endswith("(columns: name, mass_kg)")


def test_progress_is_plain_lines_off_a_terminal():
    buffer = io.StringIO()
    ctx = ConsoleContext(quiet=False, console=Console(file=buffer, width=200))
    assert list(ctx.progress(range(20), description="sweep x")) == list(range(20))
    lines = buffer.getvalue().splitlines()
    assert [line.split(" (")[0] for line in lines] == [f"sweep x: {n}/20" for n in range(2, 21, 2)]


def test_the_python_api_states_its_options_and_the_package_is_described():
    parameters = inspect.signature(hybriddesign.run_study).parameters
    assert list(parameters) == ["source", "out", "jobs", "scheduler", "quiet", "executor", "console"]
    assert all(p.kind != p.VAR_KEYWORD for p in parameters.values())
    doc = hybriddesign.__doc__
    assert "hybriddesign.run_study(" in doc and "hybriddesign.models" in doc and "DESIGN.md" not in doc


def test_titles_are_fitted_without_drawing_and_give_the_drawn_layout(tmp_path):
    """fit_titles measures text without drawing the figure: the PNG is byte for byte the one of a
    figure drawn before its titles are fitted (the layout the first draw would have given)."""
    def figure():
        fig, ax = new_figure(title="A very long figure title that cannot fit on one line of a figure this narrow, "
                                   "not even nearly, so it wraps", size_in=(4.0, 3.0))
        ax.plot([0.0, 1.0, 2.0], [1.0, 3.0, 2.0])
        return fig

    drawn = figure()
    drawn.canvas.draw()
    paths = [save_figure(fig, tmp_path / name, "f")[0] for name, fig in (("measured", figure()), ("drawn", drawn))]
    assert "\n" in drawn._suptitle.get_text()
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_a_figure_is_laid_out_once_for_both_formats(tmp_path):
    """save_figure's PNG is byte for byte matplotlib's own savefig; the SVG keeps the PNG's layout
    (savefig would lay it out again at the SVG's 72 dpi); the figure's dpi and layout engine are restored."""
    def figure():
        fig = Figure(figsize=(6.0, 3.0), layout="constrained")
        axes = fig.subplots(1, 2, sharey=True)
        for k, ax in enumerate(axes):
            ax.plot([0.0, 1.0, 2.0], [0.0, 1.5 + k, 1.0], label=f"line {k}")
            ax.set(title=f"({k}) a title", xlabel="t [s]")
            ax.legend(loc="lower right")
        axes[0].set_ylabel("y [V]")
        return fig

    fig, own, drawn = figure(), figure(), figure()
    png, svg = save_figure(fig, tmp_path, "f")
    own.savefig(tmp_path / "own.png", dpi=STYLE["dpi"], metadata={"Software": None})
    assert png.read_bytes() == (tmp_path / "own.png").read_bytes()
    drawn.dpi = STYLE["dpi"]
    FigureCanvasAgg(drawn).draw()
    assert [ax.get_position().bounds for ax in fig.axes] == [ax.get_position().bounds for ax in drawn.axes]
    assert svg.read_text().lstrip().startswith("<?xml")
    assert fig.dpi == Figure().dpi and isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine)
