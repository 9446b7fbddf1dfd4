"""Benchmark of the study runner: its overhead, and a sweep on each executor.

    python -m benchmarks.runner [--points 200] [--repeat 5] [--json]

Uses the real kind ``reproduce_damping_optimum`` with small options (one order-3
loop, 50 samples per T_e) so that a point costs a few milliseconds and the
figures show the runner rather than the physics:

- overhead: ``run_study`` (validate, run, write the folder and report) against
  calling the study function directly, median of ``--repeat`` runs;
- a Monte Carlo sweep of ``--points`` points in-process, on a 2-process pool
  (``--jobs 2``), and on a 2-worker Dask LocalCluster (cluster start-up timed
  apart), with the speed-up against in-process.

``--json`` prints the start-up figures instead (median of ``--repeat`` fresh
processes): ``python_startup_s``, ``validate_quickstart_s``, ``run_quickstart_s``,
and the CPU seconds (user + system) of the last two, which a loaded machine
inflates less than the wall times. ``--peer DIR`` times the package of another
checkout (``DIR/hybriddesign``, say the main branch) in the same run, alternating
with this one, and adds its figures (``peer_*``) and the ratios peer / this.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.machine import describe, load_average, table
from hybriddesign.studies import config as cfg
from hybriddesign.studies.registry import RunContext
from hybriddesign.studies.runner import run_study

KIND = "reproduce_damping_optimum"
OPTIONS = {"orders": [3], "d2_values": [0.5], "reference_order": 3, "t_end_te": 6.0, "samples_per_te": 50}


def study(points: int | None = None) -> dict:
    """The benchmark config; with ``points``, a Monte Carlo sweep over the non-dominant ratios."""
    config = {"name": "bench-runner", "kind": KIND, "seed": 1, "options": dict(OPTIONS)}
    if points:
        config["sweep"] = {"mode": "monte_carlo", "samples": points, "options.other_ratios": {"uniform": [0.3, 1.0]}}
    return config


def timed(function) -> tuple[float, object]:
    start = time.perf_counter()
    value = function()
    return time.perf_counter() - start, value


def overhead(out: Path, repeat: int) -> list[dict]:
    """Direct call against the full runner, median wall times."""
    loaded = cfg.load(study())
    direct = statistics.median(timed(lambda: loaded.spec.function(loaded.study, RunContext()))[0] for _ in range(repeat))
    runs = [timed(lambda: run_study(study(), out=out)) for _ in range(repeat)]
    runner = statistics.median(t for t, _ in runs)
    stages = runs[-1][1].manifest["wall_times_s"]
    return [
        {"case": "study function called directly", "wall_s": f"{direct:.4f}", "note": ""},
        {"case": "run_study (validate+run+write)", "wall_s": f"{runner:.4f}",
         "note": f"overhead {runner - direct:.4f} s: validate {stages['validate']:.4f}, write {stages['write']:.4f}"},
    ]


def sweeps(out: Path, points: int) -> list[dict]:
    """The same sweep in-process, on a process pool and on a Dask LocalCluster."""
    from distributed import LocalCluster

    rows = []
    local_s, local = timed(lambda: run_study(study(points), out=out))
    rows.append(_sweep_row("in-process", local_s, local_s, local))
    pool_s, pool = timed(lambda: run_study(study(points), out=out, jobs=2))
    rows.append(_sweep_row("--jobs 2 (process pool)", pool_s, local_s, pool))
    start_s, cluster = timed(lambda: LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0"))
    with cluster:
        dask_s, remote = timed(lambda: run_study(study(points), out=out, scheduler=cluster.scheduler_address))
    rows.append(_sweep_row("Dask LocalCluster, 2 workers", dask_s, local_s, remote, f"cluster start {start_s:.2f} s"))
    same = local.tables["sweep"].equals(pool.tables["sweep"]) and local.tables["sweep"].equals(remote.tables["sweep"])
    rows.append({"case": "tables identical on all executors", "wall_s": "", "note": str(same)})
    return rows


def _sweep_row(case: str, wall: float, reference: float, run, note: str = "") -> dict:
    points = run.metrics["points"]
    return {"case": f"{points}-point sweep, {case}", "wall_s": f"{wall:.3f}", "speed_up": f"{reference / wall:.2f}",
            "per_point_ms": f"{1e3 * wall / points:.2f}", "ok": f"{run.metrics['points_ok']}/{points}", "note": note}


QUICKSTART = Path(__file__).resolve().parents[1] / "studies" / "quickstart.toml"


def _process_s(args: list[str], package: Path) -> tuple[float, float]:
    """Wall time and CPU time (user + system) [s] of a fresh ``python3`` process running ``args``
    with the ``hybriddesign`` of the checkout ``package`` first on its path."""
    env = {**os.environ, "PYTHONPATH": str(package)}
    before, start = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True, cwd=package, env=env)
    wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def start_up(repeat: int, peer: Path | None = None) -> dict:
    """Start-up figures of the command line, each the median over fresh processes: the interpreter,
    ``validate`` and ``run``; with ``peer``, the same of that checkout, run alternately, and the ratios."""
    cli = ["-c", "from hybriddesign.cli import main; raise SystemExit(main())"]
    checkouts = {"": QUICKSTART.parents[1], **({"peer_": peer.resolve()} if peer else {})}
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"python_startup": ["-c", "pass"], "validate_quickstart": [*cli, "validate", str(QUICKSTART)],
                 "run_quickstart": [*cli, "run", str(QUICKSTART), "--out", tmp, "--quiet"]}
        times = {(prefix, case): [] for case in cases for prefix in checkouts}
        for _ in range(repeat):
            for case, args in cases.items():
                for prefix, root in checkouts.items():
                    times[prefix, case].append(_process_s(args, root))
    out = {}
    for (prefix, case), samples in times.items():
        out[f"{prefix}{case}_s"] = statistics.median(wall for wall, _ in samples)
        if case != "python_startup":
            out[f"{prefix}{case}_cpu_s"] = statistics.median(cpu for _, cpu in samples)
    if peer:
        out.update({f"{key}_peer_ratio": out[f"peer_{key}"] / out[key] for key in list(out) if not key.startswith("peer_")})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print the start-up figures as one JSON object")
    parser.add_argument("--peer", type=Path, help="with --json: also time the checkout DIR (DIR/hybriddesign)")
    args = parser.parse_args()
    if args.json:
        figures = start_up(args.repeat, args.peer)
        print(json.dumps({**figures, "runs": args.repeat, "load_average": load_average()}, indent=1))
        return
    print(describe())
    with tempfile.TemporaryDirectory() as tmp:
        print("\nrunner overhead (median of", args.repeat, "runs)")
        print(table(overhead(Path(tmp), args.repeat), ["case", "wall_s", "note"]))
        print(f"\nsweep of {args.points} points ({KIND}, options {OPTIONS})")
        print(table(sweeps(Path(tmp), args.points), ["case", "wall_s", "speed_up", "per_point_ms", "ok", "note"]))


if __name__ == "__main__":
    main()
