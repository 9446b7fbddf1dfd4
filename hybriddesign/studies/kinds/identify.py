"""Study kind ``identify``: fit a component's parameters to a bench file, write the calibrated preset.

One kind for every bench fit of ``hybriddesign.identify.bench`` (``component`` chooses):
the data against the fitted model with the residuals, a table of the fitted values with
their 95 % intervals (and the true values when the file is synthetic), and the
calibrated preset as ``files/<preset_name>.toml`` (the base preset with the fitted
values, each sourced by the fit), ready to copy into ``data/presets/<kind>/``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd
import pydantic
import tomli_w
from matplotlib.figure import Figure

from hybriddesign import presets
from hybriddesign.identify import bench
from hybriddesign.identify.least_squares import Fit
from hybriddesign.models.params import Params, edge_name, from_si
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

#: per component: preset kind, (x column, x label, x edge factor), fitted channels (column, label)
COMPONENTS = {
    "propulsor": ("propulsor", ("speed", "speed (rad/s)"), {"thrust": "thrust (N)", "torque": "torque (N m)"}),
    "generator": ("generator", ("speed", "speed (rad/s)"), {"voltage": "line-to-line peak EMF (V)"}),
    "battery": ("battery", ("time", "time (s)"), {"voltage": "terminal voltage (V)"}),
}


class Options(pydantic.BaseModel):
    """Options of ``identify``."""

    model_config = pydantic.ConfigDict(extra="forbid")

    component: Literal["propulsor", "generator", "battery"]
    data: str = pydantic.Field(description="bench CSV: a path or a file of data/benchdata")
    base_preset: str = pydantic.Field(description="preset of the component's kind the fit starts from")
    preset_name: str = pydantic.Field(pattern=r"^[a-z0-9][a-z0-9.-]*$", description="name of the calibrated preset")
    soc0: float = pydantic.Field(0.8, ge=0, le=1, description="battery: SoC at rest at the start of the log")
    shooting: Literal["single", "multiple"] = "single"
    segments: int = pydantic.Field(8, ge=2, description="multiple shooting: segments")


def _fits(opt: Options, data: bench.BenchData, base) -> dict[str, Fit]:
    if opt.component == "propulsor":
        return bench.fit_propulsor(data, base)
    if opt.component == "generator":
        return {"voltage": bench.fit_back_emf(data, base)}
    return {"voltage": bench.fit_thevenin(data, base, opt.soc0, opt.shooting, opt.segments)}


def _read(opt: Options) -> bench.BenchData:
    readers = {"propulsor": bench.thrust_stand, "generator": bench.voltage_ramp, "battery": bench.current_steps}
    return readers[opt.component](opt.data)


@register("identify", options=Options, hardware={})
def identify(study: Study, ctx: RunContext) -> StudyResult:
    """Fit a component's parameters to a bench file (least squares, exact Jacobians) and write the calibrated preset."""
    opt: Options = study.options
    kind = COMPONENTS[opt.component][0]
    base = presets.load(kind, opt.base_preset)
    with ctx.stage("read"):
        data = _read(opt)
    with ctx.stage("fit"):
        fits = _fits(opt, data, base)
    ctx.record_solver("scipy least_squares (trf, CasADi exact Jacobian)" if opt.shooting == "single" or
                      opt.component != "battery" else "constrained Gauss-Newton (multiple shooting)")
    table = _table(fits, data)
    result = StudyResult(metrics=_metrics(fits, data), tables={"fit": table, "data": _data_table(opt, data, fits)},
                         figures={"data_vs_model": _figure(opt, data, fits)}, notes=[_note(opt, data, table, fits)])
    if all(f.ok for f in fits.values()):
        result.files[f"{opt.preset_name}.toml"] = calibrated_preset(kind, opt.base_preset, fits, data, study.name)
    return result


def _table(fits: dict[str, Fit], data: bench.BenchData) -> pd.DataFrame:
    rows = []
    for channel, fit in fits.items():
        for name in fit.names:
            truth = data.truth.get(name, np.nan)
            rows.append(dict(parameter=name, channel=channel, value_si=fit.values[name], ci95_si=fit.ci[name],
                             truth_si=truth, within_ci=bool(abs(fit.values[name] - truth) <= fit.ci[name]),
                             converged=fit.converged, unidentifiable="; ".join(fit.unidentifiable)))
    return pd.DataFrame(rows)


def _metrics(fits: dict[str, Fit], data: bench.BenchData) -> dict[str, float]:
    first = next(iter(fits.values()))
    metrics = {"converged": int(all(f.converged for f in fits.values())),
               "identified": int(all(f.ok for f in fits.values())),
               "n_points": first.n_points, "rmse": first.rmse}
    for channel, fit in fits.items():
        metrics[f"rmse_{channel}"] = fit.rmse
        metrics[f"fit_s_{channel}"] = fit.solve_s
        for name in fit.names:
            key = name.replace(".", "_")
            metrics[f"fit_{key}"], metrics[f"ci95_{key}"] = fit.values[name], fit.ci[name]
    if data.truth:
        checks = [f.against(data.truth) for f in fits.values()]
        names = [n for f in fits.values() for n in f.names]
        metrics["max_rel_error_vs_truth"] = max(c["max_rel_error_vs_truth"] for c in checks)
        metrics["truth_within_ci"] = float(np.sum([c["truth_within_ci"] * len(f.names)
                                                   for c, f in zip(checks, fits.values())]) / len(names))
    return metrics


def _data_table(opt: Options, data: bench.BenchData, fits: dict[str, Fit]) -> pd.DataFrame:
    x, _ = COMPONENTS[opt.component][1]
    frame = data.frame.iloc[1:] if opt.component == "battery" else data.frame  # the trajectory's first row is x0
    out = {x: frame[x].to_numpy()}
    for channel, fit in fits.items():
        out[channel] = frame[channel].to_numpy()
        out[f"{channel}_model"] = out[channel] + fit.residuals
        out[f"{channel}_residual"] = fit.residuals
    return pd.DataFrame(out)


def _figure(opt: Options, data: bench.BenchData, fits: dict[str, Fit]) -> Figure:
    (x, xlabel), labels = COMPONENTS[opt.component][1], COMPONENTS[opt.component][2]
    table = _data_table(opt, data, fits)
    fig = Figure(figsize=(5.0 * len(fits), 5.5))
    axes = fig.subplots(2, len(fits), squeeze=False, sharex="col", height_ratios=(3, 1))
    for k, channel in enumerate(fits):
        top, bottom = axes[0, k], axes[1, k]
        top.plot(table[x], table[channel], ".", ms=4, label="data")
        top.plot(table[x], table[f"{channel}_model"], "-", label="fitted model")
        top.set_ylabel(labels[channel])
        top.legend()
        bottom.plot(table[x], table[f"{channel}_residual"], ".", ms=3)
        bottom.axhline(0.0, color="k", lw=0.5)
        bottom.set_xlabel(xlabel)
        bottom.set_ylabel("model - data")
    fig.suptitle(f"{opt.component}: {data.path.name}")
    fig.tight_layout()
    return fig


def calibrated_preset(kind: str, base_name: str, fits: dict[str, Fit], data: bench.BenchData, study: str) -> str:
    """The TOML text of the base preset with the fitted fields replaced, each sourced by its fit."""
    base = presets.read(kind, base_name)
    fields = Params.registry[kind].edge_fields()
    values, sources = dict(base.values), {k: f"as preset {kind}/{base_name}: {v}" for k, v in base.sources.items()}
    synthetic = any("SYNTHETIC" in line for line in data.header)
    for fit in fits.values():
        for name in fit.names:
            field = next(f for f in fields.values() if f.name == name.partition(".")[2])
            key, unit = edge_name(field), field.metadata["unit"]
            values[key] = float(from_si(fit.values[name], unit))
            sources[key] = (f"fit: study {study}, least squares on {data.path.name}"
                            f"{' (SYNTHETIC data)' if synthetic else ''}, {fit.n_points} points, rmse {fit.rmse:.3g}; "
                            f"95 % CI +/- {from_si(fit.ci[name], unit):.3g} {unit}")
    fitted = ", ".join(n for f in fits.values() for n in f.names)
    description = f"{base.description}; calibrated: {fitted} fitted to {data.path.name}" + \
        (" (synthetic data)" if synthetic else "")
    return tomli_w.dumps({"description": description, "values": values, "sources": sources})


def _note(opt: Options, data: bench.BenchData, table: pd.DataFrame, fits: dict[str, Fit]) -> str:
    lines = [f"Fit of {opt.component} parameters to `{data.path.name}` ({data.header[0] if data.header else 'no header'}); "
             f"start values from preset `{opt.base_preset}`."]
    for row in table.itertuples():
        truth = "" if np.isnan(row.truth_si) else f" (true {row.truth_si:.6g}, {'inside' if row.within_ci else 'OUTSIDE'} the interval)"
        lines.append(f"- `{row.parameter}` = {row.value_si:.6g} +/- {row.ci95_si:.3g} (SI, 95 %){truth}")
    for channel, fit in fits.items():
        if not fit.ok:
            lines.append(f"- {channel}: NOT a result: converged {fit.converged} ({fit.message}); "
                         f"unidentifiable {list(fit.unidentifiable)}; no preset written.")
    return "\n".join(lines)
