"""Study kind ``reproduce_damping_optimum``: step responses of the prototype loops (sec. 5.2, fig. 5.3)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pydantic

from hybriddesign.control.damping_optimum import prototype_step_response
from hybriddesign.control.lti import step_metrics
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

if TYPE_CHECKING:  # pandas and matplotlib are imported by the run, not when a config is validated
    import pandas as pd
    from matplotlib.figure import Figure


MAX_SAMPLES = 1e7  # time samples of one step response (80 MB a float array)


class Options(pydantic.BaseModel):
    """Options of ``reproduce_damping_optimum``; times in units of T_e."""

    model_config = pydantic.ConfigDict(extra="forbid")

    orders: list[pydantic.conint(ge=2, le=10)] = pydantic.Field([2, 3, 4, 5, 6], min_length=1)
    d2_values: list[pydantic.confloat(gt=0, le=2)] = pydantic.Field([0.35, 0.5, 0.7], min_length=1)
    other_ratios: float = pydantic.Field(0.5, gt=0, le=2, description="D3..Dn")
    reference_order: int = pydantic.Field(4, ge=2, le=10, description="order of the headline metrics")
    t_end_te: float = pydantic.Field(12.0, gt=3, le=1000)
    samples_per_te: int = pydantic.Field(2000, ge=50, le=100_000, description="time samples per T_e")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "Options":
        tags = [tag(d2) for d2 in self.d2_values]
        if len(set(tags)) != len(tags):
            raise ValueError(f"d2_values {self.d2_values} give repeated metric tags {tags} (resolution 0.01)")
        if self.t_end_te * self.samples_per_te > MAX_SAMPLES:
            raise ValueError(f"t_end_te x samples_per_te = {self.t_end_te * self.samples_per_te:g} time samples: "
                             f"expected at most {MAX_SAMPLES:g} (memory)")
        if self.reference_order not in self.orders:
            raise ValueError(f"reference_order {self.reference_order} is not among orders {self.orders}")
        return self


def tag(d2: float) -> str:
    """Metric suffix of a D2 value: 0.5 -> ``d050``, 0.35 -> ``d035``."""
    return f"d{round(d2 * 100):03d}"


def prototype_ratios(order: int, d2: float, others: float) -> list[float]:
    """D2..Dn of an order-``order`` prototype with the dominant ratio ``d2``."""
    return [d2] + [others] * (order - 2)


@register("reproduce_damping_optimum", options=Options, hardware={})
def reproduce_damping_optimum(study: Study, ctx: RunContext) -> StudyResult:
    """Step responses of damping-optimum prototype loops 1/A_c(s) (eq. 5.1-5.2), orders and D2 varied."""
    import pandas as pd

    opt: Options = study.options
    t = np.linspace(0.0, opt.t_end_te, int(opt.t_end_te * opt.samples_per_te) + 1)  # T_e = 1
    rows, responses = [], {}
    with ctx.stage("step responses"):
        for order in ctx.progress(opt.orders, description="orders"):
            for d2 in opt.d2_values:
                ratios = prototype_ratios(order, d2, opt.other_ratios)
                y = prototype_step_response(t, ratios)
                m = step_metrics(t, y)
                responses[order, d2] = y
                rows.append(dict(order=order, d2=d2, other_ratios=opt.other_ratios, overshoot_pct=m.overshoot_pct,
                                 rise_time_te=m.rise_time, settling_time_2pct_te=m.settling_time,
                                 steady_state_error=m.steady_state_error))
    table = pd.DataFrame(rows)
    return StudyResult(
        metrics=_metrics(table, opt.reference_order),
        tables={"metrics": table},
        figures={"step_responses": _figure(t, responses, opt)},
        notes=[_note(table, opt.reference_order)],
    )


def _metrics(table: pd.DataFrame, reference_order: int) -> dict[str, float]:
    metrics: dict[str, float] = {}
    for row in table.itertuples():
        suffix = tag(row.d2)
        metrics[f"overshoot_pct_order{row.order}_{suffix}"] = float(row.overshoot_pct)
        if row.order != reference_order:
            continue
        metrics[f"overshoot_pct_{suffix}"] = float(row.overshoot_pct)
        for name in ("rise_time_te", "settling_time_2pct_te"):
            value = float(getattr(row, name))
            if math.isfinite(value):  # an aperiodic response never reaches the reference
                metrics[f"{name}_{suffix}"] = value
    return metrics


def _figure(t: np.ndarray, responses: dict, opt: Options) -> Figure:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    by_order, by_d2 = fig.subplots(1, 2, sharey=True)
    d2_main = min(opt.d2_values, key=lambda d: abs(d - 0.5))
    for order in opt.orders:
        by_order.plot(t, responses[order, d2_main], label=f"n = {order}")
    for d2 in opt.d2_values:
        by_d2.plot(t, responses[opt.reference_order, d2], label=f"D2 = {d2:g}")
    by_order.set_title(f"(a) order n, D2 = {d2_main:g}, D3..Dn = {opt.other_ratios:g}")
    by_d2.set_title(f"(b) n = {opt.reference_order}, D3..Dn = {opt.other_ratios:g}")
    for ax in (by_order, by_d2):
        ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
        ax.set_xlabel("t / T_e")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")  # empty under a step response; "best" scans every sample at every draw
    by_order.set_ylabel("y / y_R")
    return fig


def _note(table: pd.DataFrame, order: int) -> str:
    parts = []
    for r in table[table.order == order].itertuples():
        reach = "never reaches the reference" if math.isnan(r.rise_time_te) else f"reaches the reference at {r.rise_time_te:.2f} T_e"
        parts.append(f"D2 = {r.d2:g}: overshoot {r.overshoot_pct:.2f} %, {reach}, 2 % settling {r.settling_time_2pct_te:.2f} T_e")
    return (
        f"Order-{order} prototype (thesis fig. 5.3; thesis: about 6 % overshoot and 1.8-2.1 T_e with all ratios 0.5, "
        f"no overshoot with D2 = 0.35): {'; '.join(parts)}. The thesis' 1.8-2.1 T_e is the time the response first "
        "reaches the reference, not a 2 % settling time."
    )
