"""Result folders: ``results/<study-name>/<YYYYmmdd-HHMMSS>-<confighash>/``.

A run folder holds::

    config.toml      the resolved config (every default filled in)
    manifest.json    versions, git commit, solver settings, seeds, wall times per stage, notes
    metrics.json     the flat headline figures (names carry units)
    tables/<name>.csv and .parquet
    figures/<name>.png and .svg
    files/<name>     text files a study writes (a fitted preset TOML)
    report.md, report.html

Writing is atomic: everything goes to a hidden temporary folder beside the final
one, which is renamed into place only when complete; on any error (or Ctrl-C)
the temporary folder is removed, so no half-written run folder remains. The run
folder gets the mode the umask gives (``0777 & ~umask``), like any folder. A
figure without data is not written (the report notes it). The time stamp is UTC.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

import pandas as pd
import tomli_w

from hybriddesign.report.document import write_report
from hybriddesign.report.plots import has_data, save_figure
from hybriddesign.studies.registry import StudyResult


def config_hash(resolved: Mapping[str, Any]) -> str:
    """Eight hex digits identifying a resolved config."""
    text = json.dumps(resolved, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def plain_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as JSON values: numpy scalars unwrapped, non-finite numbers as null.

    Raises ``TypeError`` for a value that is not a number, string or boolean.
    """
    out = {}
    for name, value in metrics.items():
        value = value.item() if hasattr(value, "item") and callable(value.item) else value
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        if value is not None and not isinstance(value, (bool, int, float, str)):
            raise TypeError(f"metric {name!r} = {value!r}: expected a number, string or boolean")
        out[str(name)] = value
    return out


def write_run(out: Path, resolved: Mapping[str, Any], result: StudyResult, manifest: dict[str, Any]) -> Path:
    """Write one run folder under ``out/<name>/`` atomically; return its path.

    ``manifest`` gets ``created_utc``, ``config_hash`` and the ``write`` wall time.
    """
    start = time.perf_counter()
    now = datetime.now(timezone.utc)
    digest = config_hash(resolved)
    parent = Path(out) / str(resolved["name"])
    parent.mkdir(parents=True, exist_ok=True)
    final = _free_name(parent, f"{now:%Y%m%d-%H%M%S}-{digest}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=parent))
    try:
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700
        (tmp / "config.toml").write_text(tomli_w.dumps(dict(resolved)))
        (tmp / "metrics.json").write_text(json.dumps(plain_metrics(result.metrics), indent=2, allow_nan=False) + "\n")
        for name, table in result.tables.items():
            write_table(pd.DataFrame(table), tmp / "tables", safe_name(name))
        for name, text in result.files.items():
            (tmp / "files").mkdir(exist_ok=True)
            (tmp / "files" / safe_name(name)).write_text(text)
        notes = list(result.notes)
        for name, figure in result.figures.items():
            if has_data(figure):
                save_figure(figure, tmp / "figures", safe_name(name))
            else:
                notes.append(f"Figure `{name}` not written: it has no data.")
        manifest = {**manifest, "created_utc": now.strftime("%Y-%m-%d %H:%M:%S"), "config_hash": digest,
                    "notes": notes}
        manifest.setdefault("wall_times_s", {})["write"] = time.perf_counter() - start
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2, default=str) + "\n")
        write_report(tmp)
        tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def writable_problem(out: Path) -> str:
    """Why run folders cannot be made under ``out`` (``""`` if they can); leaves nothing behind."""
    probe = Path(out).absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    try:
        Path(tempfile.mkdtemp(prefix=".hybriddesign-probe-", dir=probe)).rmdir()
    except OSError as exc:
        return f"cannot create folders in {probe}: {exc.strerror or exc}"
    return ""


def keep_file(out: Path, resolved: Mapping[str, Any]) -> Path:
    """Where a sweep keeps its finished points until its run folder is written."""
    return Path(out) / str(resolved["name"]) / f".sweep-{config_hash(resolved)}.jsonl"


def write_table(table: pd.DataFrame, folder: Path, name: str) -> None:
    """Write ``table`` as CSV and Parquet (mixed-type columns stored as text in Parquet)."""
    folder.mkdir(parents=True, exist_ok=True)
    table = table.rename(columns=str)
    table.to_csv(folder / f"{name}.csv", index=False)
    mixed = [c for c in table.columns if table[c].dtype == object and table[c].map(type).nunique() > 1]
    table.astype({c: str for c in mixed}).to_parquet(folder / f"{name}.parquet", index=False)


def safe_name(name: str) -> str:
    """A file-name-safe version of a table or figure name."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._")
    return cleaned or "unnamed"


def _free_name(parent: Path, name: str) -> Path:
    """``parent/name``, or ``name-2``, ``name-3``... if a run of the same second exists."""
    candidate, n = parent / name, 1
    while candidate.exists():
        n += 1
        candidate = parent / f"{name}-{n}"
    return candidate
