"""The sizing's part-load fuel line is the simulated engine's (sizing/fuel_line.py)."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.models import engine as em
from hybriddesign.models import vehicle
from hybriddesign.models.params import to_si
from hybriddesign.sizing import fuel_line
from hybriddesign.sizing import hardware as hw
from hybriddesign.sizing import headline
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions, prepared_fields
from hybriddesign.sizing.space import SizingSpace

from conftest import REPO_ROOT

CATALOGUE = load_catalogue()
OPTIONS = SizingOptions(part_load_fuel=1)
PART_LOAD = 0.4  # the codesign designs hover at 35-39 % of rated power


def _throttle_for(engine, power, speed):
    """Throttle at which the engine gives shaft ``power`` W at ``speed`` (bisection; power rises with throttle)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if em.shaft_power(engine, mid, speed) < power else (lo, mid)
    return lo


def _sizing_flow(name, shaft_power, options):
    """The sizing's fuel flow of catalogue engine ``name``, kg/s, when it delivers ``shaft_power`` W."""
    space = SizingSpace.from_catalogue(CATALOGUE)
    axis = space.axis("engine")
    engines = space.subset(engine=[axis.labels.index(name)]).axis("engine")
    v = {k: float(a[0]) for k, a in prepared_fields(engines, options).items()}
    idle, marginal = fuel_line.line(v, options.part_load_fuel)
    electrical = options.conversion_efficiency * shaft_power
    return float(vehicle.fuel_flow(electrical, marginal, options.conversion_efficiency, idle))


@pytest.mark.parametrize("name", ["RCV DF70", "Zenoah G320RC"])
def test_sizing_burns_what_the_simulated_engine_burns_at_two_loads(name):
    row = CATALOGUE.get("engines", name)
    engine, _ = hw.engine_from_row(row)
    speed = engine.max_power / engine.max_torque
    constant = dataclasses.replace(OPTIONS, part_load_fuel=0)
    for load in (PART_LOAD, fuel_line.BSFC_LOAD):
        throttle = _throttle_for(engine, load * engine.max_power, speed)
        power = float(em.shaft_power(engine, throttle, speed))
        simulated = float(em.fuel_mass_flow(engine, throttle, speed))
        assert _sizing_flow(name, power, OPTIONS) == pytest.approx(simulated, rel=1e-9)
        # the thesis' constant BSFC agrees only where the row's BSFC was matched (at 40 %: -18.5 % DF70, -9.7 % G320RC)
        gap = _sizing_flow(name, power, constant) / simulated - 1.0
        assert abs(gap) < 1e-6 if load == fuel_line.BSFC_LOAD else gap < -0.05


def test_a_designs_sizing_fuel_flow_is_its_engines_at_hover():
    data = headline.read_design(REPO_ROOT / "examples" / "designs" / "hybrid_hexa_catalogue.toml")
    h = hw.load({**data, "options": {**data.get("options", {}), "part_load_fuel": 1}})
    e, power = h.parts["engine"], h.design["hover_power_w"]
    speed = e.max_power / e.max_torque
    simulated = float(em.fuel_mass_flow(e, _throttle_for(e, power / h.options.conversion_efficiency, speed), speed))
    assert h.design["fuel_flow_kg_per_h"] / 3600.0 == pytest.approx(simulated, rel=1e-9)
    assert float(fuel_line.design_fuel_flow(h, power)) * 3600.0 == pytest.approx(h.design["fuel_flow_kg_per_h"], rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(max_power=st.floats(500.0, 40000.0), bsfc_g_per_kwh=st.floats(250.0, 1200.0),
       loads=st.lists(st.floats(0.05, 1.0), min_size=2, max_size=2, unique=True))
def test_fuel_flow_rises_with_power_and_bsfc_falls_towards_rated_power(max_power, bsfc_g_per_kwh, loads):
    """Fuel flow rises with shaft power; BSFC falls towards rated power, through the row's BSFC at BSFC_LOAD."""
    bsfc = to_si(bsfc_g_per_kwh, "g_per_kwh")
    f = fuel_line.sizing_fields(max_power, bsfc)
    low, high = sorted(loads)

    def flow(x):
        return float(vehicle.fuel_flow(x * max_power, f["engine_marginal_bsfc"], 1.0, f["engine_idle_flow"]))

    assert flow(low) < flow(high)
    assert flow(low) / low > flow(high) / high
    assert flow(fuel_line.BSFC_LOAD) / (fuel_line.BSFC_LOAD * max_power) == pytest.approx(bsfc, rel=1e-12)
