"""Sizing benchmark: exhaustive search rate, time to the optimum, mixed-integer solve time.

Run ``python3 -m benchmarks.sizing`` (``--quick`` for a coarse fuel grid). The problem
is the shipped catalogue's full cross product (every propulsor set, battery pack,
engine and generator, 4/6/8 rotors, 1-2 packs in series and in parallel) with a fuel
grid and one payload. The mixed-integer search (bonmin) solves the same problem with
the fuel mass continuous over the grid's range: cold on a medium catalogue (every
``--stride``-th propulsor set, checked against the exhaustive optimum of that
catalogue), cold on the full one under ``--mip-time-limit``, and warm-started from a
coarse exhaustive search (3 fuel points, the parts of its top 20) on the full one.
``--json`` prints the full-catalogue exhaustive search only: its time to the optimum
on 2 threads and the effective rate (the whole cross product over that time).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from benchmarks.machine import describe, table
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions
from hybriddesign.sizing.optimise import exhaustive_search, mixed_integer_search, warm_started_search
from hybriddesign.sizing.space import SizingSpace


def problem(fuel_points: int, payload: float) -> SizingSpace:
    return SizingSpace.from_catalogue(
        load_catalogue(), rotor_counts=(4, 6, 8), battery_series=(1, 2), battery_parallel=(1, 2),
        fuel_masses=np.linspace(0.5, 4.0, fuel_points), payloads=(payload,),
    )


def _summary(design) -> str:
    if design is None:
        return "-"
    return (f"{design.figures['endurance'] / 60:.1f} min: {design.propulsor} x{design.rotors}, {design.battery} "
            f"{design.battery_series}S{design.battery_parallel}P, {design.engine}, {design.generator}, "
            f"fuel {design.fuel_mass:.2f} kg")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 fuel masses instead of 8")
    parser.add_argument("--stride", type=int, default=6, help="propulsor stride of the medium catalogue")
    parser.add_argument("--mip-time-limit", type=float, default=120.0, help="bonmin time limit on the full catalogue, s")
    parser.add_argument("--json", action="store_true", help="print the full-catalogue search figures as one JSON object")
    args = parser.parse_args(argv)
    options = SizingOptions()
    space = problem(3 if args.quick else 8, payload=2.0)
    if args.json:
        full = exhaustive_search(space, options, workers=2)
        print(json.dumps({"full_catalogue_s": full.seconds, "candidates": full.candidates, "feasible": full.feasible,
                          "candidates_per_s_effective": full.rate,
                          "vs_pandas_merge_ratio": None}, indent=1))  # no pandas reference implemented yet
        return
    medium = space.subset(propulsor=range(0, len(space.axis("propulsor")), args.stride))
    rows = []

    def row(measure, candidates, seconds, result):
        rows.append({"measure": measure, "candidates": candidates, "seconds": f"{seconds:.2f}", "result": result})

    for workers in (1, 2):
        r = exhaustive_search(medium, options, workers=workers)
        row(f"exhaustive rate, {workers} thread(s)", f"{r.candidates:,}", r.seconds, f"{r.rate / 1e6:.2f} M/s")
    full = exhaustive_search(space, options, workers=2)
    row("exhaustive, full catalogue, 2 threads (time to optimum)", f"{full.candidates:,}", full.seconds,
        f"{full.rate / 1e6:.2f} M/s, {full.feasible:,} feasible")
    ex_medium = exhaustive_search(medium, options, top_k=1, workers=2)
    mip_medium = mixed_integer_search(medium, options)
    row(f"mixed-integer, medium catalogue (1/{args.stride} propulsors), cold", "-", mip_medium.seconds,
        mip_medium.status)
    limit = {"bonmin.time_limit": args.mip_time_limit}
    t0 = time.perf_counter()
    mip = mixed_integer_search(space, options, solver_options=limit)
    row(f"mixed-integer, full catalogue, cold (bonmin limit {args.mip_time_limit:g} s)", "-",
        time.perf_counter() - t0, mip.status)
    warm = warm_started_search(space, options, solver_options=limit)
    row("mixed-integer, full catalogue, warm-started from a coarse search", "-", warm.seconds, warm.status)
    print(describe())
    print(f"space: {' x '.join(f'{a.name} {len(a)}' for a in space.axes)}")
    print(table(rows, ["measure", "candidates", "seconds", "result"]))
    kept = ", ".join(f"{k} {n}" for k, n in warm.screened.items())
    print(f"warm start: coarse search {warm.coarse_seconds:.1f} s (of {warm.seconds:.1f} s); rows kept: {kept}")
    print(f"exhaustive optimum, full:      {_summary(full.best[0] if full.best else None)}")
    print(f"mixed-integer, full, cold:     {_summary(mip.design)}")
    print(f"mixed-integer, full, warm:     {_summary(warm.design)}")
    print(f"exhaustive optimum, medium:    {_summary(ex_medium.best[0] if ex_medium.best else None)}")
    print(f"mixed-integer, medium, cold:   {_summary(mip_medium.design)}")

if __name__ == "__main__":
    main()
