"""The pieces every reproduction kind shares (studies.common): step figures, event policy,
sensitivity table, one-parameter fits."""

import math

import numpy as np
import pandas as pd
import pydantic
import pytest

from hybriddesign import presets
from hybriddesign.sim.simulate import Event, SimResult
from hybriddesign.studies import common
from hybriddesign.studies.common import Assumed

T = np.arange(0.0, 1.0001, 0.01)


def _record():
    """1 V before the step at 0.2 s, a dip to 0.5 V at 0.3 s, back to 1 V by 0.5 s (linear)."""
    v = np.interp(T, [0.0, 0.2, 0.3, 0.5, 1.0], [1.0, 1.0, 0.5, 1.0, 1.0])
    return pd.DataFrame({"v": v}, index=pd.Index(T, name="time_s"))


def test_step_figures_absolute_and_relative_bands():
    f = _record()
    absolute = common.step_figures(f, "v", 0.2, recovery_band=0.1, settling_band=0.1)
    assert absolute["voltage_dip_v"] == pytest.approx(0.5)
    assert absolute["recovery_s"] == pytest.approx(0.26, abs=1e-9)  # 0.9 V reached at 0.46 s
    assert absolute["settling_s"] == pytest.approx(0.26, abs=1e-9)
    relative = common.step_figures(f, "v", 0.2, recovery_band=0.2, relative=True, names={"recovery": "back_s"})
    assert relative == {"voltage_dip_v": pytest.approx(0.5), "back_s": pytest.approx(0.26, abs=1e-9)}
    shifted = common.step_figures(f, "v", 0.2, reference=0.95, recovery_band=0.02)
    assert shifted["recovery_s"] == pytest.approx(0.28, abs=1e-9)  # 0.93 V first passed at 0.472 s: sample 0.48 s


def test_event_policy_records_the_event_instead_of_the_figures():
    done = SimResult(_record())
    stopped = SimResult(_record(), [Event(0.4, "out_of_range", "bus_voltage = 12 V below 42 V")])
    figures = lambda r: {"dip": 1.0}  # noqa: E731
    assert common.figures_of(done, figures) == {"dip": 1.0}
    assert common.figures_of(stopped, figures) == {
        "event": "out_of_range at 0.400 s: bus_voltage = 12 V below 42 V", "event_time_s": 0.4}


class _Options(pydantic.BaseModel):
    sensor_lag_s: float = 0.005


def test_sensitivity_rows_in_edge_units_with_options_tables_and_failures():
    battery = presets.load("battery", "lipo-12s-10000-25c")
    assumed = (Assumed("battery", "resistance_points", "pack resistance", "assumed"),
               Assumed("options", "sensor_lag_s", "sensor lag", "assumed"))

    def figures(hw, opt):
        if opt.sensor_lag_s > 0.006:
            raise RuntimeError("steady state not found\nsecond line")
        return {"r0": hw["battery"].resistance_points[0], "lag": opt.sensor_lag_s}

    table = common.sensitivity(assumed, {"battery": battery}, _Options(), figures, (0.5, 2.0))
    assert list(table.parameter) == ["pack resistance"] * 2 + ["sensor lag"] * 2
    assert table.r0[1] == pytest.approx(2.0 * battery.resistance_points[0], rel=1e-12)
    assert table.value[1] == pytest.approx([2e3 * r for r in battery.resistance_points], rel=1e-12)  # mohm
    assert table.unit[0] == "mohm" and table.unit[2] == "s"
    assert table.lag[2] == pytest.approx(0.0025) and table.value[3] == pytest.approx(0.01)
    assert table.error[3] == "steady state not found" and not isinstance(table.error[2], str)


def test_fit_solves_names_its_metrics_and_reports_an_event_on_the_way():
    hardware = {"battery": presets.load("battery", "lipo-12s-10000-25c")}
    capacity = hardware["battery"].capacity
    figures = lambda hw: {"runtime_h": hw["battery"].capacity / capacity, "other": 1.0}  # noqa: E731
    fitted = common.fit_parameter(hardware, "battery", "capacity", figures, "runtime_h", 3.0)
    assert fitted["factor"] == pytest.approx(3.0, rel=1e-3)
    assert fitted["value"] == pytest.approx(fitted["factor"] * capacity, rel=1e-12)
    assert common.fit_metrics(fitted, "capacity_c", ("runtime_h",), tag="x_") == {
        "fit_capacity_c": fitted["value"], "fit_x_runtime_h": fitted["runtime_h"]}
    assert set(common.fit_metrics(fitted, "scale", value="factor")) == {"fit_scale", "fit_runtime_h", "fit_other"}

    def stopping(factor):
        return ({"event": "non_finite at 0.1 s: v is NaN"} if factor > 4 else {"runtime_h": factor}), None

    failed, record = common.fit(stopping, "runtime_h", 3.0, "the lags")
    assert record is None and common.fit_metrics(failed, "scale") == {}
    assert failed["error"] == "the run at the lags x 16 gave no runtime_h: non_finite at 0.1 s: v is NaN"
    assert math.isclose(common.fit(stopping, "runtime_h", 3.0, "the lags", bracket=(1.0, 4.0))[0]["factor"], 3.0,
                        rel_tol=1e-3)
