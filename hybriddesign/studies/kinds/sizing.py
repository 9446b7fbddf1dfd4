"""Sizing study kinds: catalogue search with trade-off plots, thesis table 3.2, sec. 6.3.

- ``sizing``: exhaustive search over catalogue part combinations (thesis sec. 3.3):
  best hybrid and battery-only endurance against payload (the trade-off curve), the
  Pareto front of two objectives, the ranked table of real part combinations and the
  mass and power breakdown of the chosen design.
- ``reproduce_sizing_table32``: thesis table 3.2 (quad/hex input power at 50 and
  75 % throttle, 18-30 inch propellers) from the catalogue's propulsor rows.
- ``reproduce_hybrid_vs_battery``: the sec. 6.3 comparison (fig. 6.17) with the mass
  accounting stated, in both readings of the thesis' figures.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
import pydantic

from hybriddesign.models import vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import to_si
from hybriddesign.report.plots import axis_label, label_from_name, new_figure
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.design import FIGURE_UNITS, edge_value
from hybriddesign.sizing.evaluate import SizingOptions, prepared_fields
from hybriddesign.sizing.headline import TABLES, catalogue_breakdown
from hybriddesign.sizing.optimise import OBJECTIVES, exhaustive_search, warm_started_search
from hybriddesign.sizing.pareto import pareto_search
from hybriddesign.sizing.space import PART_AXES, SizingSpace
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

# Thesis table 3.2 (l. 822-829): diameter in -> quad thrust kg / input power W at 50 % and 75 % throttle.
# The hex columns are 1.5 x the quad columns (same per-motor figures, six motors).
THESIS_TABLE_3_2 = {
    18: (5.3, 572.8, 11.18, 1626.0), 20: (6.7, 635.5, 13.37, 1673.0), 22: (8.8, 936.0, 17.44, 2522.0),
    24: (10.35, 1075.0, 20.02, 2664.0), 26: (16.85, 1766.0, 29.45, 4330.0), 28: (16.62, 1709.0, 31.84, 4570.0),
    30: (18.31, 1789.0, 34.18, 4545.0),
}
CONFIGURATIONS = {"quad": 4, "hex": 6}


# ---------------------------------------------------------------- sizing search


class SizingStudyOptions(pydantic.BaseModel):
    """Options of ``sizing``: the parts (catalogue names; omitted = the whole table), counts and grids."""

    model_config = pydantic.ConfigDict(extra="forbid")

    propulsors: list[str] | None = None
    batteries: list[str] | None = None
    engines: list[str] | None = None
    generators: list[str] | None = None
    rotor_counts: list[pydantic.conint(ge=3, le=16)] = pydantic.Field([4, 6, 8], min_length=1)
    battery_series: list[pydantic.conint(ge=1, le=4)] = pydantic.Field([1, 2], min_length=1)
    battery_parallel: list[pydantic.conint(ge=1, le=4)] = pydantic.Field([1, 2], min_length=1)
    fuel_kg: list[pydantic.confloat(gt=0, le=50)] = pydantic.Field([0.5, 1.0, 1.5, 2.0, 3.0, 4.0], min_length=1)
    payloads_kg: list[pydantic.confloat(ge=0, le=100)] = pydantic.Field([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], min_length=1)
    design_payload_kg: float = pydantic.Field(2.0, ge=0, description="payload of the chosen design (one of payloads_kg)")
    objective: str = pydantic.Field("endurance", description="ranks the designs at design_payload_kg (trade-off: endurance)")
    pareto_objectives: list[str] = pydantic.Field(["endurance", "take_off_mass"], min_length=2)
    top_k: int = pydantic.Field(10, ge=1, le=1000)
    sizing: dict[str, float] = pydantic.Field({}, description="SizingOptions overrides, edge-unit keys")
    workers: int = pydantic.Field(2, ge=1, le=64, description="search threads (run --jobs N overrides)")
    refine: bool = pydantic.Field(False, description=(
        "refine the chosen design by the warm-started mixed-integer search (fuel mass continuous between "
        "the grid's ends), started from the grid's optimum among the parts of its top 20 designs"))
    check_grades: bool = pydantic.Field(True, description=(
        "search the design payload again without the grade-C (and D) catalogue rows: does the optimum survive?"))

    @pydantic.field_validator("propulsors", "batteries", "engines", "generators")
    @classmethod
    def _known_parts(cls, names: list[str] | None, info: pydantic.ValidationInfo) -> list[str] | None:
        if names is not None:
            if not names:
                raise ValueError("expected at least one catalogue name (omit the key for the whole table)")
            for name in names:
                _catalogue_name(info.field_name, name)
        return names

    @pydantic.field_validator("objective")
    @classmethod
    def _objective(cls, value: str) -> str:
        if value not in OBJECTIVES:
            raise ValueError(f"expected one of {', '.join(OBJECTIVES)}")
        return value

    @pydantic.field_validator("pareto_objectives")
    @classmethod
    def _pareto(cls, values: list[str]) -> list[str]:
        bad = [v for v in values if v not in OBJECTIVES]
        if bad:
            raise ValueError(f"{bad[0]!r} is not an objective: expected names from {', '.join(OBJECTIVES)}")
        return values

    @pydantic.field_validator("sizing")
    @classmethod
    def _sizing(cls, values: dict[str, float]) -> dict[str, float]:
        _sizing_options(values)
        return values

    @pydantic.model_validator(mode="after")
    def _design_payload(self) -> "SizingStudyOptions":
        if self.design_payload_kg not in self.payloads_kg:
            raise ValueError(f"design_payload_kg = {self.design_payload_kg:g} is not among payloads_kg {self.payloads_kg}")
        return self


def _catalogue_name(table: str, name: str) -> str:
    """``name`` if the catalogue table holds it; else ValueError (a config error) with the closest names."""
    try:
        load_catalogue().get(table, name)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None
    return name


def _sizing_options(values: dict[str, float]) -> SizingOptions:
    """SizingOptions from edge-unit keys; an unknown key is a ValueError with did-you-mean."""
    try:
        return SizingOptions.from_edge(values)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None


def complete_space(space: SizingSpace, options: SizingOptions) -> tuple[SizingSpace, dict[str, int]]:
    """``space`` without the catalogue rows that lack a figure sizing needs, and the count dropped per table.

    Such rows fail the ``catalogue_figures`` constraint in every combination, so the
    search result is the same; leaving them out makes it several times faster.
    """
    keep, dropped = {}, {}
    for axis in space.axes:
        if axis.name in PART_AXES:
            known = np.isfinite(prepared_fields(axis, options)[f"{axis.name}_known"])
            keep[axis.name] = np.flatnonzero(known)
            dropped[axis.name] = int((~known).sum())
    return space.subset(**keep), dropped


WEAK_GRADES = ("C", "D")  # catalogue reliability grades the optimum is checked without


def _space(opt: SizingStudyOptions, without_grades: tuple[str, ...] = ()) -> SizingSpace:
    catalogue = load_catalogue()
    tables = {}
    for role, table in TABLES.items():
        frame = catalogue.table(table)
        names = getattr(opt, table)
        keep = ~frame["reliability"].isin(without_grades) & (True if names is None else frame["name"].isin(names))
        tables[role] = frame[keep].reset_index(drop=True)
    return SizingSpace.from_tables(tables, rotor_counts=opt.rotor_counts, battery_series=opt.battery_series,
                                   battery_parallel=opt.battery_parallel, fuel_masses=opt.fuel_kg,
                                   payloads=opt.payloads_kg)


def _summary(d: Any) -> str:
    return (f"{d.propulsor} x{d.rotors}, {d.battery} {d.battery_series}S{d.battery_parallel}P, {d.engine}, "
            f"{d.generator}, fuel {d.fuel_mass:.4g} kg")


@register("sizing", options=SizingStudyOptions, hardware={}, uses_jobs=True)
def sizing(study: Study, ctx: RunContext) -> StudyResult:
    """Catalogue sizing search: endurance-payload trade-off, Pareto front, ranked designs, breakdown (sec. 3.3)."""
    opt: SizingStudyOptions = study.options
    options = SizingOptions.from_edge(opt.sizing)
    space, dropped = complete_space(_space(opt), options)
    if 0 in space.shape:
        empty = [a.name for a in space.axes if len(a) == 0]
        raise ValueError(f"no {empty[0]} row has all the figures sizing needs (rows dropped: {dropped})")
    workers = ctx.jobs or opt.workers  # --jobs, if given, overrides the option
    ctx.record_solver("exhaustive_search", workers=workers, candidates=space.size)
    rows, ranked, chosen = [], None, None
    payload_axis = space.axis("payload").values["payload"]
    with ctx.stage("search"):
        for i in ctx.progress(range(len(payload_axis)), description="payloads"):
            sub = space.subset(payload=[i])
            hybrid = exhaustive_search(sub, options, "endurance", top_k=opt.top_k, workers=workers)
            battery = exhaustive_search(sub, options, "battery_only_endurance", top_k=1, workers=workers)
            rows.append(_tradeoff_row(payload_axis[i], hybrid, battery))
            if payload_axis[i] == opt.design_payload_kg:
                ranked = hybrid if opt.objective == "endurance" else exhaustive_search(
                    sub, options, opt.objective, top_k=opt.top_k, workers=workers)
                chosen = ranked.best[0] if ranked.best else None
    tradeoff = pd.DataFrame(rows)
    with ctx.stage("pareto"):
        at_design = space.subset(payload=[list(payload_axis).index(opt.design_payload_kg)])
        found = pareto_search(at_design, options, opt.pareto_objectives)
        front = edge_columns(found)
    tables = {"tradeoff": tradeoff, "ranked": ranked.table(), "pareto": front,
              "failures": pd.DataFrame({"constraint": list(ranked.failures), "candidates": list(ranked.failures.values())})}
    tables = {k: t for k, t in tables.items() if len(t)}  # no feasible design: no ranked table or front
    figures = {"tradeoff": _tradeoff_figure(tradeoff)}
    if len(front):
        figures["pareto"] = _pareto_figure(front, opt.pareto_objectives)
    metrics: dict[str, Any] = {"candidates": int(space.size),
                               "feasible_at_design_payload": ranked.feasible,
                               "pareto_points": len(front), "pareto_feasible": found.attrs["feasible"],
                               **{f"pareto_missing_{o}": m for o, m in found.attrs["missing"].items() if m}}
    notes = [_search_note(space, dropped, opt)]
    if "cost" in (opt.objective, *opt.pareto_objectives):
        notes.append(_cost_note(space, found.attrs, opt))
    if chosen is not None:
        sub = at_design.subset(**_indices(at_design, chosen))
        masses, powers = catalogue_breakdown(sub, chosen, options)
        tables["breakdown"] = _breakdown_table(chosen, masses, powers)
        figures["breakdown"] = _breakdown_figure(chosen, masses, powers)
        tables["parts"] = parts_table(chosen)
        notes.append("Reliability grades of the chosen parts (catalogue README: A maker datasheet or the thesis, B "
                     "reputable secondary source, C weak, D wholly derived): " + ", ".join(f"{r.role} {r.name} {r.reliability}" for r in tables["parts"].itertuples())
                     + ".")
        if opt.check_grades:
            with ctx.stage("without grade C"):
                metrics.update(_without_weak_grades(opt, options, chosen, notes))
        metrics.update({"endurance_min": chosen.figures["endurance"] / 60.0,
                        "battery_only_endurance_min": chosen.figures["battery_only_endurance"] / 60.0,
                        "take_off_mass_kg": chosen.figures["take_off_mass"],
                        "hover_power_w": chosen.figures["hover_power"], "design": _summary(chosen)})
        notes.append(f"Chosen design at {opt.design_payload_kg:g} kg payload ({opt.objective}): {_summary(chosen)}; "
                     f"endurance {chosen.figures['endurance'] / 60:.1f} min, take-off mass "
                     f"{chosen.figures['take_off_mass']:.2f} kg.")
        if opt.refine:
            with ctx.stage("refine"):
                # the whole fuel grid in the coarse screen, so that the chosen design's parts are among those refined
                refined = warm_started_search(at_design, options, opt.objective, fuel_points=max(2, len(opt.fuel_kg)))
            ctx.record_solver("bonmin (warm-started)", status=refined.status, seconds=refined.seconds)
            metrics.update(_refined_metrics(refined))
            notes.append(_refined_note(refined, chosen, opt.objective))
    elif ranked.feasible:
        notes.append(f"None of the {ranked.feasible} feasible designs at {opt.design_payload_kg:g} kg payload has a "
                     f"known {opt.objective}: no ranked table or chosen design.")
    else:
        notes.append(f"No feasible design at {opt.design_payload_kg:g} kg payload; failures: {ranked.failures}.")
    for row in tradeoff.itertuples():
        metrics[f"hybrid_endurance_min_payload{row.payload_kg:g}kg"] = row.hybrid_endurance_min
        metrics[f"battery_only_endurance_min_payload{row.payload_kg:g}kg"] = row.battery_only_endurance_min
    return StudyResult(metrics=metrics, tables=tables, figures=figures, notes=notes)


def parts_table(d: Any) -> pd.DataFrame:
    """The chosen parts with their catalogue reliability grade and source."""
    catalogue = load_catalogue()
    rows = []
    for role, table in TABLES.items():
        row = catalogue.get(table, getattr(d, role))
        rows.append({"role": role, "name": row["name"], "reliability": row["reliability"], "source": row["source"]})
    return pd.DataFrame(rows)


def _without_weak_grades(opt: SizingStudyOptions, options: SizingOptions, chosen: Any, notes: list[str]) -> dict[str, Any]:
    """The optimum at the design payload searched again without the grade-C and D rows; appends its note."""
    weak = "/".join(WEAK_GRADES)
    space, _ = complete_space(_space(opt, WEAK_GRADES), options)
    axis = space.axis("payload").values["payload"]
    best = None
    if 0 not in space.shape and opt.design_payload_kg in axis:
        sub = space.subset(payload=[list(axis).index(opt.design_payload_kg)])
        found = exhaustive_search(sub, options, opt.objective, top_k=1, workers=opt.workers)
        best = found.best[0] if found.best else None
    survives = best is not None and _summary(best) == _summary(chosen)
    if best is None:
        notes.append(f"Without the grade-{weak} catalogue rows no design is feasible at {opt.design_payload_kg:g} kg "
                     "payload: the optimum rests on them.")
        return {"optimum_survives_without_grade_c": False}
    verdict = "survives: the same design" if survives else f"does not survive: the best is {_summary(best)}"
    notes.append(f"Without the grade-{weak} catalogue rows the optimum {verdict}, endurance "
                 f"{best.figures['endurance'] / 60:.1f} min against {chosen.figures['endurance'] / 60:.1f} min.")
    return {"optimum_survives_without_grade_c": survives, "optimum_without_grade_c_design": _summary(best),
            "optimum_without_grade_c_endurance_min": best.figures["endurance"] / 60.0}


def _refined_metrics(refined: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"refined_status": refined.status, "refined_seconds": refined.seconds}
    if refined.design is not None:
        out.update(refined_design=_summary(refined.design), refined_fuel_kg=refined.design.fuel_mass,
                   refined_endurance_min=refined.design.figures["endurance"] / 60.0)
    return out


def _refined_note(refined: Any, chosen: Any, objective: str) -> str:
    if refined.design is None:
        return f"Mixed-integer refinement ({objective}) found no design: {refined.status}."
    d = refined.design
    same = all(getattr(d, k) == getattr(chosen, k) for k in (*PART_AXES, "rotors"))
    found = f"the same parts, fuel {d.fuel_mass:.3g} kg" if same else _summary(d)
    return (f"Mixed-integer refinement ({objective}, bonmin warm-started from the grid search, "
            f"{refined.seconds:.1f} s, {refined.status}): {found}; endurance {d.figures['endurance'] / 60:.1f} min "
            f"against the grid's {chosen.figures['endurance'] / 60:.1f} min.")


def _cost_note(space: SizingSpace, attrs: dict[str, Any], opt: SizingStudyOptions) -> str:
    """How many rows have a price, and what the designs without a cost leave out of the ranking and the front."""
    options = SizingOptions.from_edge(opt.sizing)
    priced = {a.name: (int(prepared_fields(a, options)[f"{a.name}_priced"].sum()), len(a))
              for a in space.axes if a.name in PART_AXES}
    coverage = ", ".join(f"{name} {n} of {total}" for name, (n, total) in priced.items())
    feasible = attrs["feasible"]
    missing = attrs["missing"].get("cost", 0)
    text = (f"Cost is the sum of the chosen parts' catalogue prices (price_usd, each propulsor set and pack "
            f"counted); a design with an unpriced part has no cost (NaN, never 0) and is left out of any ranking "
            f"or front by cost. Rows with a price: {coverage}.")
    if "cost" in opt.pareto_objectives and feasible:
        front = "so there is no Pareto front" if missing == feasible else \
            f"the Pareto front ranks the other {feasible - missing}"
        text += (f" Of the {feasible} feasible designs at {opt.design_payload_kg:g} kg payload, {missing} have no "
                 f"cost: {front}.")
    return text


def _indices(space: SizingSpace, d: Any) -> dict[str, list[int]]:
    """Entry index of each axis that holds the design's choice."""
    chosen = {"propulsor": d.propulsor, "rotors": f"{d.rotors:g}", "battery": d.battery,
              "battery_series": f"{d.battery_series:g}", "battery_parallel": f"{d.battery_parallel:g}",
              "engine": d.engine, "generator": d.generator, "fuel_mass": f"{d.fuel_mass:g}", "payload": f"{d.payload:g}"}
    return {a.name: [a.labels.index(chosen[a.name])] for a in space.axes}


def _tradeoff_row(payload: float, hybrid: Any, battery: Any) -> dict[str, Any]:
    best = hybrid.best[0] if hybrid.best else None
    other = battery.best[0] if battery.best else None
    return {"payload_kg": float(payload),
            "hybrid_endurance_min": best.figures["endurance"] / 60.0 if best else math.nan,
            "hybrid_take_off_mass_kg": best.figures["take_off_mass"] if best else math.nan,
            "hybrid_design": _summary(best) if best else "",
            "battery_only_endurance_min": other.figures["battery_only_endurance"] / 60.0 if other else math.nan,
            "battery_only_take_off_mass_kg": other.figures["take_off_mass"] if other else math.nan,
            "feasible_candidates": hybrid.feasible}


def _tradeoff_figure(table: pd.DataFrame) -> Any:
    fig, ax = new_figure("Endurance against payload: best catalogue designs",
                         axis_label("payload", "kg"), axis_label("hover endurance", "min"))
    ax.plot(table.payload_kg, table.hybrid_endurance_min, "o-", label="hybrid (fuel burn-off)")
    ax.plot(table.payload_kg, table.battery_only_endurance_min, "s--",
            label="battery-only (same take-off mass, power-source mass as battery)")
    values = table[["hybrid_endurance_min", "battery_only_endurance_min"]].to_numpy(dtype=float)
    top = np.nanmax(values) if np.isfinite(values).any() else math.nan
    # headroom above the highest point, so that the wide legend covers no curve (at 0 kg too)
    if math.isfinite(top):
        ax.set_ylim(0, 1.3 * top)
    else:
        ax.set_ylim(bottom=0)
    ax.legend(loc="upper right")
    return fig


EDGE_UNITS = {**FIGURE_UNITS, "fuel_mass": "kg", "payload": "kg"}  # objective -> edge unit


def edge_name(objective: str) -> str:
    """Column name of an objective in edge units: ``endurance`` -> ``endurance_min``."""
    return f"{objective}_{EDGE_UNITS[objective]}" if objective in EDGE_UNITS else objective


def edge_columns(front: pd.DataFrame) -> pd.DataFrame:
    """A front's SI objective columns in edge units (``endurance`` s -> ``endurance_min``)."""
    out = front.copy()
    for name in [c for c in front.columns if c in EDGE_UNITS]:
        out[edge_name(name)] = edge_value(out.pop(name), EDGE_UNITS[name])
    return out


def _pareto_figure(front: pd.DataFrame, objectives: list[str]) -> Any:
    x, y = (edge_name(o) for o in objectives[:2])
    fig, ax = new_figure(f"Pareto front ({len(front)} designs)", label_from_name(x), label_from_name(y))
    ax.plot(front[x], front[y], "o-", drawstyle="steps-post")
    return fig


def _breakdown_table(d: Any, masses: dict[str, float], powers: dict[str, float]) -> pd.DataFrame:
    needed = {k: d.figures[k] for k in ("hover_power", "climb_power", "cruise_power", "peak_power")}
    rows = [{"group": "mass", "item": k, "value": v, "unit": "kg"} for k, v in masses.items()]
    rows.append({"group": "mass", "item": "total (take-off mass)", "value": sum(masses.values()), "unit": "kg"})
    rows += [{"group": "power required", "item": k, "value": v, "unit": "W"} for k, v in needed.items()]
    rows += [{"group": "power available", "item": k, "value": v, "unit": "W"} for k, v in powers.items()]
    return pd.DataFrame(rows)


def _breakdown_figure(d: Any, masses: dict[str, float], powers: dict[str, float]) -> Any:
    fig, (mass_ax, power_ax) = new_figure(f"Chosen design: {d.rotors} x {d.propulsor}", ncols=2, size_in=(11, 4.2))
    mass_ax.barh(list(masses), list(masses.values()))
    mass_ax.set_xlabel(axis_label("mass", "kg"))
    mass_ax.set_title(f"mass, take-off {sum(masses.values()):.2f} kg")
    needed = {k.replace("_power", ""): d.figures[k] for k in ("hover_power", "climb_power", "cruise_power", "peak_power")}
    power_ax.barh(list(needed), list(needed.values()), color="C1", label="required")
    power_ax.barh(list(powers), list(powers.values()), color="C2", label="available")
    power_ax.set_xlabel(axis_label("electrical power", "w"))
    power_ax.set_title("power: required and available")
    power_ax.legend()
    return fig


def _search_note(space: SizingSpace, dropped: dict[str, int], opt: SizingStudyOptions) -> str:
    shape = ", ".join(f"{a.name} {len(a)}" for a in space.axes)
    return (f"Exhaustive search over {space.size:,} candidates ({shape}). Catalogue rows missing a figure the "
            f"sizing needs were left out (they fail `catalogue_figures` in any combination): {dropped}. "
            "Battery-only endurance: the same aircraft (take-off mass, propulsors) with the whole power-source mass "
            "spent on the battery type, best over the feasible hybrid candidates of each payload.")


# ---------------------------------------------------------------- thesis table 3.2


class Table32Options(pydantic.BaseModel):
    """Options of ``reproduce_sizing_table32``: which catalogue rows stand for each table diameter."""

    model_config = pydantic.ConfigDict(extra="forbid")

    diameter_window_in: float = pydantic.Field(1.5, gt=0, le=5, description="rows within this of the table diameter")
    diameter_correction: bool = pydantic.Field(True, description="scale power by d_row / D (momentum theory)")
    tolerance_pct: float = pydantic.Field(10.0, gt=0, description="accepted |error| of the reproduced power")


def table32_rows(propulsors: pd.DataFrame, diameter_in: float, window_in: float) -> pd.DataFrame:
    """The catalogue propulsor rows standing for a table-3.2 diameter: ``|d - D| <= window``."""
    return propulsors[(propulsors["prop_diameter_in"] - diameter_in).abs() <= window_in + 1e-9]


def power_at_thrust(rows: pd.DataFrame, thrust: float, diameter_in: float, correct: bool) -> np.ndarray:
    """Input power (W) of each row at per-motor ``thrust`` (N), from its 50/75/100 % test curve.

    :func:`vehicle.curve_power` (log-log interpolation of the three test points);
    with ``correct`` a row of diameter ``d`` is moved to the table's ``D`` by momentum
    theory at equal figure of merit, ``P ~ T^1.5 / D`` (sec. 3.9), i.e. ``x d / D``.
    """
    thrusts = tuple(rows[f"thrust_{p}pct_n"].to_numpy(float) for p in (50, 75, 100))
    powers = tuple(rows[f"input_power_{p}pct_w"].to_numpy(float) for p in (50, 75, 100))
    scale = rows["prop_diameter_in"].to_numpy(float) / diameter_in if correct else 1.0
    return np.asarray(vehicle.curve_power(thrust, thrusts, powers)) * scale


def reproduce_table32(propulsors: pd.DataFrame, opt: Table32Options) -> pd.DataFrame:
    """Thesis table 3.2 against the catalogue, one row per diameter, configuration and throttle.

    The table gives the aircraft's thrust (kg) and input power (W) at 50 and 75 %
    throttle from the average per-motor figures of several propulsor sets per
    diameter (which sets is not stated). The thrust a set gives at 50 % throttle
    depends on its motor KV and test voltage, not on the diameter, so the
    reproducible figure is the power the aircraft needs at the table's thrust:
    ``n x mean_rows P(T / n)`` (:func:`power_at_thrust`), compared with the table's
    power. The rows' own mean thrust and power at that throttle are listed beside it.
    """
    out = []
    for diameter, (t50, p50, t75, p75) in THESIS_TABLE_3_2.items():
        rows = table32_rows(propulsors, diameter, opt.diameter_window_in)
        for name, n in CONFIGURATIONS.items():
            k = n / 4  # the table's hex columns are 1.5 x quad
            for throttle, thrust_kg, power_w in ((50, t50 * k, p50 * k), (75, t75 * k, p75 * k)):
                per_motor = thrust_kg * GRAVITY / n
                model = n * float(np.mean(power_at_thrust(rows, per_motor, diameter, opt.diameter_correction)))
                out.append({
                    "diameter_in": diameter, "configuration": name, "throttle_pct": throttle,
                    "thesis_thrust_kg": thrust_kg, "thesis_power_w": power_w, "catalogue_power_w": model,
                    "error_pct": 100.0 * (model / power_w - 1.0), "rows": len(rows),
                    "row_diameters_in": " ".join(f"{d:g}" for d in sorted(set(rows["prop_diameter_in"]))),
                    "rows_mean_thrust_kg": n * rows[f"thrust_{throttle}pct_n"].mean() / GRAVITY,
                    "rows_mean_power_w": n * rows[f"input_power_{throttle}pct_w"].mean(),
                })
    table = pd.DataFrame(out)
    table["within_tolerance"] = table["error_pct"].abs() <= opt.tolerance_pct
    return table


def hover_power_fraction(propulsors: pd.DataFrame, thrust_to_weight: float = 2.0) -> np.ndarray:
    """Per row: input power at ``1 / thrust_to_weight`` of full thrust over full-throttle power.

    Sec. 3.3: "thrust to weight ratio of 2 allows multirotor to hover at approx. 50 %
    rated propulsion system power"; momentum theory alone gives ``2^-1.5 = 0.35``.
    """
    thrusts = tuple(propulsors[f"thrust_{p}pct_n"].to_numpy(float) for p in (50, 75, 100))
    powers = tuple(propulsors[f"input_power_{p}pct_w"].to_numpy(float) for p in (50, 75, 100))
    return np.asarray(vehicle.curve_power(thrusts[2] / thrust_to_weight, thrusts, powers)) / powers[2]


@register("reproduce_sizing_table32", options=Table32Options, hardware={})
def reproduce_sizing_table32(study: Study, ctx: RunContext) -> StudyResult:
    """Thesis table 3.2 (quad/hex input power at 50/75 % throttle, 18-30 in) from the catalogue propulsors."""
    opt: Table32Options = study.options
    propulsors = load_catalogue().table("propulsors")
    table = reproduce_table32(propulsors, opt)
    fraction = hover_power_fraction(propulsors)
    half_throttle = (propulsors.thrust_50pct_n / propulsors.thrust_100pct_n).to_numpy(float)
    quad = table[table.configuration == "quad"]
    metrics: dict[str, Any] = {
        "max_abs_error_pct": float(table.error_pct.abs().max()),
        "cells_within_tolerance": int(table.within_tolerance.sum()), "cells": len(table),
        "hover_power_fraction_tw2_median": float(np.median(fraction)),
        "thrust_50pct_over_100pct_median": float(np.median(half_throttle)),
    }
    for r in quad.itertuples():
        metrics[f"error_pct_{r.diameter_in}in_{r.throttle_pct}pct"] = float(r.error_pct)
    worst = table.loc[table.error_pct.abs().idxmax()]
    moved = ", moved to the table diameter by P ~ 1/D" if opt.diameter_correction else ""
    note = (
        f"Rule: the catalogue rows within {opt.diameter_window_in:g} in of each table diameter, power at the table's "
        f"per-motor thrust from each row's test curve{moved}, "
        f"averaged. {metrics['cells_within_tolerance']} of {len(table)} cells within {opt.tolerance_pct:g} %; worst "
        f"{worst.diameter_in} in at {worst.throttle_pct} %: {worst.error_pct:+.1f} % (rows at {worst.row_diameters_in} in). "
        "The catalogue has no 20-inch set, and the thesis' 20-inch figures are more efficient than its own 18- and "
        "22-inch ones (ideal/electrical power 0.60 against 0.52 and 0.55 at 50 %). The thrust columns are not "
        "reproducible from the diameter: the rows' mean thrust at 50 % throttle (column rows_mean_thrust_kg) "
        "depends on the motor KV and test voltage of the sets chosen. "
        f"Thesis: thrust-to-weight 2 hovers at about 50 % of rated power. Over the {len(propulsors)} catalogue sets, "
        f"hover at half the full thrust takes a median {100 * np.median(fraction):.0f} % of full-throttle power "
        f"(10-90 %: {100 * np.percentile(fraction, 10):.0f}-{100 * np.percentile(fraction, 90):.0f} %) and more than "
        f"50 % throttle (50 % throttle gives a median {100 * np.median(half_throttle):.0f} % of full thrust)."
    )
    return StudyResult(metrics=metrics, tables={"table32": table}, figures={"table32": _table32_figure(table)}, notes=[note])


def _table32_figure(table: pd.DataFrame) -> Any:
    fig, axes = new_figure("Thesis table 3.2: input power at the table's thrust", axis_label("propeller diameter", "in"),
                           axis_label("input power", "w"), ncols=2, size_in=(11, 4.2))
    for ax, name in zip(axes, CONFIGURATIONS):
        for throttle, colour in ((50, "C0"), (75, "C1")):
            rows = table[(table.configuration == name) & (table.throttle_pct == throttle)]
            ax.plot(rows.diameter_in, rows.thesis_power_w, "o", color=colour, label=f"thesis {throttle} %")
            ax.plot(rows.diameter_in, rows.catalogue_power_w, "x--", color=colour, label=f"catalogue {throttle} %")
        ax.set_title(name)
        ax.legend()
    return fig


# ---------------------------------------------------------------- sec. 6.3 hybrid against battery


class HybridVsBatteryOptions(pydantic.BaseModel):
    """Options of ``reproduce_hybrid_vs_battery``: the thesis' sec. 6.3 figures and the parts counted."""

    model_config = pydantic.ConfigDict(extra="forbid")

    electrical_power_w: float = pydantic.Field(1500.0, gt=0, description="thesis: 1500 W at medium-high load")
    fuel_flow_ml_per_min: float = pydantic.Field(30.0, gt=0, description="thesis sec. 6.2.1 / 6.3")
    duration_h: float = pydantic.Field(1.0, gt=0, description="thesis reference interval")
    unit_mass_kg: float = pydantic.Field(6.0, gt=0, description="thesis: engine, generator, rectifier, fuel")
    quoted_unit_wh_per_kg: float = pydantic.Field(300.0, gt=0, description="thesis' quoted hybrid energy density")
    pack_energy_wh: float = pydantic.Field(400.0, gt=0, description="thesis: the UAV pack gives about 400 Wh")
    pack_mass_kg: float = pydantic.Field(3.0, gt=0, description="thesis: pack with supporting equipment about 3 kg")
    quoted_battery_wh_per_kg: float = pydantic.Field(140.0, gt=0, description="thesis' quoted battery energy density")
    engine: str = "Zenoah G320RC"
    generator: str = "Maytech MTO6374-170-HA-C"
    fuel: str = "gasoline (thesis)"
    sizing: dict[str, float] = pydantic.Field({}, description="SizingOptions overrides (power_unit_mass_kg, ...)")
    max_mass_kg: float = pydantic.Field(15.0, gt=0, description="range of power-source mass in the figure")

    @pydantic.field_validator("engine", "generator", "fuel")
    @classmethod
    def _known(cls, name: str, info: pydantic.ValidationInfo) -> str:
        return _catalogue_name({"engine": "engines", "generator": "generators", "fuel": "fuels"}[info.field_name], name)

    @pydantic.field_validator("sizing")
    @classmethod
    def _sizing(cls, values: dict[str, float]) -> dict[str, float]:
        _sizing_options(values)
        return values


def hybrid_accounting(opt: HybridVsBatteryOptions) -> tuple[pd.DataFrame, dict[str, float]]:
    """The masses of the hybrid unit for the reference interval, item by item (kg), and its figures.

    Engine and generator from the catalogue, rectifier/mounts and the fuel system from
    :class:`SizingOptions` (``power_unit_mass``, ``fuel_system_fraction``), fuel =
    flow x duration x density.
    """
    catalogue, o = load_catalogue(), SizingOptions.from_edge(opt.sizing)
    density = float(catalogue.get("fuels", opt.fuel)["density_kg_per_m3"])
    fuel = to_si(opt.fuel_flow_ml_per_min, "ml_per_min") * opt.duration_h * 3600.0 * density
    items = [
        ("engine", float(catalogue.get("engines", opt.engine)["mass_kg"]), f"catalogue: {opt.engine}"),
        ("generator", float(catalogue.get("generators", opt.generator)["mass_kg"]), f"catalogue: {opt.generator}"),
        ("rectifier, mounts, cooling", o.power_unit_mass, "SizingOptions.power_unit_mass (assumed)"),
        ("fuel", fuel, f"{opt.fuel_flow_ml_per_min:g} ml/min x {opt.duration_h:g} h x {density:g} kg/m3"),
        ("tank and lines", o.fuel_system_fraction * fuel, "SizingOptions.fuel_system_fraction x fuel (assumed)"),
    ]
    table = pd.DataFrame(items, columns=["item", "mass_kg", "source"])
    energy = opt.electrical_power_w * opt.duration_h
    dry = float(table.mass_kg[~table.item.isin(["fuel", "tank and lines"])].sum())
    return table, {"energy_wh": energy, "wet_kg": float(table.mass_kg.sum()), "dry_kg": dry, "fuel_kg": fuel,
                   "fuel_system_kg": o.fuel_system_fraction * fuel}


@register("reproduce_hybrid_vs_battery", options=HybridVsBatteryOptions, hardware={})
def reproduce_hybrid_vs_battery(study: Study, ctx: RunContext) -> StudyResult:
    """Thesis sec. 6.3 (fig. 6.17): hybrid unit against battery packs of equal energy, both mass readings."""
    opt: HybridVsBatteryOptions = study.options
    items, h = hybrid_accounting(opt)
    energy = h["energy_wh"]
    packs = math.ceil(energy / opt.pack_energy_wh - 1e-9)
    battery_density = opt.pack_energy_wh / opt.pack_mass_kg
    readings = pd.DataFrame([
        {"reading": "thesis figures: 1500 Wh over the 6 kg unit (fuel included)", "energy_wh": energy,
         "mass_kg": opt.unit_mass_kg, "wh_per_kg": energy / opt.unit_mass_kg},
        {"reading": "thesis quoted 300 Wh/kg (implies this mass)", "energy_wh": energy,
         "mass_kg": energy / opt.quoted_unit_wh_per_kg, "wh_per_kg": opt.quoted_unit_wh_per_kg},
        {"reading": "this accounting, wet (engine, generator, rectifier, fuel, tank)", "energy_wh": energy,
         "mass_kg": h["wet_kg"], "wh_per_kg": energy / h["wet_kg"]},
        {"reading": "this accounting, dry unit + fuel, no tank", "energy_wh": energy,
         "mass_kg": h["wet_kg"] - h["fuel_system_kg"], "wh_per_kg": energy / (h["wet_kg"] - h["fuel_system_kg"])},
        {"reading": f"battery: {packs} packs of {opt.pack_energy_wh:g} Wh / {opt.pack_mass_kg:g} kg",
         "energy_wh": packs * opt.pack_energy_wh, "mass_kg": packs * opt.pack_mass_kg, "wh_per_kg": battery_density},
        {"reading": "battery: thesis quoted 140 Wh/kg, mass for the same energy", "energy_wh": energy,
         "mass_kg": energy / opt.quoted_battery_wh_per_kg, "wh_per_kg": opt.quoted_battery_wh_per_kg},
    ])
    fuel_specific = energy / h["fuel_kg"]  # Wh of bus energy per kg of fuel
    crossover = h["dry_kg"] / (1.0 - battery_density / (fuel_specific / (1.0 + h["fuel_system_kg"] / h["fuel_kg"])))
    metrics = {
        "hybrid_wh_per_kg_thesis_masses": energy / opt.unit_mass_kg,
        "hybrid_wh_per_kg_quoted": opt.quoted_unit_wh_per_kg,
        "hybrid_unit_mass_kg_accounted": h["wet_kg"],
        "hybrid_wh_per_kg_accounted": energy / h["wet_kg"],
        "fuel_kg": h["fuel_kg"],
        "battery_wh_per_kg": battery_density,
        "battery_packs_for_equal_energy": packs,
        "battery_mass_kg_for_equal_energy": packs * opt.pack_mass_kg,
        "mass_ratio_battery_over_hybrid": packs * opt.pack_mass_kg / opt.unit_mass_kg,
        "energy_density_ratio_thesis_masses": energy / opt.unit_mass_kg / battery_density,
        "energy_density_ratio_quoted": opt.quoted_unit_wh_per_kg / opt.quoted_battery_wh_per_kg,
        "crossover_power_source_mass_kg": crossover,
    }
    note = (
        f"Mass accounting (table `hybrid_unit`): {', '.join(f'{r.item} {r.mass_kg:.2f} kg' for r in items.itertuples())}; "
        f"total {h['wet_kg']:.2f} kg for {energy:g} Wh, {energy / h['wet_kg']:.0f} Wh/kg. The thesis' own figures "
        f"(1500 Wh, 6 kg) give {energy / opt.unit_mass_kg:.0f} Wh/kg, not the quoted {opt.quoted_unit_wh_per_kg:g} Wh/kg, "
        f"which would need {energy / opt.quoted_unit_wh_per_kg:.1f} kg: more than the unit without fuel "
        f"({h['dry_kg']:.2f} kg here), less than with it. The battery packs give {battery_density:.0f} Wh/kg "
        f"({opt.pack_energy_wh:g} Wh / {opt.pack_mass_kg:g} kg; quoted: about {opt.quoted_battery_wh_per_kg:g}); "
        f"{packs} packs ({packs * opt.pack_mass_kg:g} kg) match the energy. Ratios: "
        f"{metrics['energy_density_ratio_thesis_masses']:.2f} (thesis masses) or "
        f"{metrics['energy_density_ratio_quoted']:.2f} (quoted densities), the thesis' 'two-fold'. The hybrid stores "
        f"more energy per kg than the battery above a power-source mass of {crossover:.1f} kg (fixed dry mass, then "
        f"fuel and tank at {fuel_specific:.0f} Wh per kg of fuel)."
    )
    return StudyResult(metrics=metrics, tables={"readings": readings, "hybrid_unit": items},
                       figures={"energy_vs_mass": _energy_figure(opt, h, battery_density, readings)}, notes=[note])


def _energy_figure(opt: HybridVsBatteryOptions, h: dict[str, float], battery_density: float, readings: pd.DataFrame) -> Any:
    """Bus energy against power-source mass: hybrid (dry mass, then fuel + tank) and battery (fig. 6.17)."""
    fig, ax = new_figure("Hybrid unit against battery (thesis sec. 6.3, fig. 6.17)",
                         axis_label("power-source mass", "kg"), axis_label("energy at the DC bus", "wh"))
    mass = np.linspace(0.0, opt.max_mass_kg, 301)
    per_kg = h["energy_wh"] / (h["fuel_kg"] + h["fuel_system_kg"])  # Wh per kg of fuel with its tank
    ax.plot(mass, np.where(mass > h["dry_kg"], (mass - h["dry_kg"]) * per_kg, np.nan), label="hybrid (this accounting)")
    ax.plot(mass, battery_density * mass, "--", label=f"battery {battery_density:.0f} Wh/kg")
    for r, marker in zip(readings.itertuples(), "o^sDvP"):
        ax.plot(r.mass_kg, r.energy_wh, marker, ls="none", label=f"{r.reading}")
    ax.legend(fontsize=7)
    return fig
