"""Identification: fits recover known parameters of synthetic data within their intervals; bad input is named."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from hybriddesign import presets
from hybriddesign.identify import bench, least_squares, synthetic

BASES = {kind: presets.load(kind, name) for kind, name in synthetic.BASES.items()}
PROP_TRUTH = synthetic.SHIPPED["propulsor-tyto-synthetic.csv"][2]
BATTERY_TRUTH = synthetic.SHIPPED["battery-steps-synthetic.csv"][2]


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_files_are_what_the_generator_makes():
    for name, text in synthetic.shipped(BASES).items():
        assert (bench.DATA_DIR / name).read_text() == text, f"{name}: regenerate with synthetic.shipped"


def test_propulsor_truth_within_ci_in_90_percent_of_seeds(tmp_path):
    hits = []
    for seed in range(50):
        data = bench.thrust_stand(write(tmp_path, "p.csv", synthetic.thrust_stand(BASES["propulsor"], PROP_TRUTH, seed)))
        fits = bench.fit_propulsor(data, BASES["propulsor"])
        for fit in fits.values():
            assert fit.ok
            hits.append(fit.against(data.truth)["truth_within_ci"])
    assert np.mean(hits) >= 0.9


def test_back_emf_truth_within_ci_in_90_percent_of_seeds(tmp_path):
    truth, hits = {"generator.kv": 16.5}, []
    for seed in range(20):
        data = bench.voltage_ramp(write(tmp_path, "g.csv", synthetic.voltage_ramp(BASES["generator"], truth, seed)))
        fit = bench.fit_back_emf(data, BASES["generator"]).check()
        hits.append(fit.against(truth)["truth_within_ci"])
        assert fit.against(truth)["max_rel_error_vs_truth"] < 0.01
    assert np.mean(hits) >= 0.9


def test_thevenin_truth_within_ci_in_90_percent_of_seeds(tmp_path):
    steps, hits = ((20, 0.0), (60, 30.0), (100, 0.0)), []
    for seed in range(20):
        text = synthetic.current_steps(BASES["battery"], BATTERY_TRUTH, 0.8, seed, dt=1.0, steps=steps)
        fit = bench.fit_thevenin(bench.current_steps(write(tmp_path, "b.csv", text)), BASES["battery"], 0.8).check()
        hits.append(fit.against(BATTERY_TRUTH)["truth_within_ci"])
    assert np.mean(hits) >= 0.9


def test_multiple_shooting_finds_the_single_shooting_optimum():
    data = bench.current_steps("battery-steps-synthetic.csv")
    single = bench.fit_thevenin(data, BASES["battery"], synthetic.SOC0)
    multiple = bench.fit_thevenin(data, BASES["battery"], synthetic.SOC0, shooting="multiple", segments=4)
    assert single.ok and multiple.ok
    for name in single.names:
        assert multiple.values[name] == pytest.approx(single.values[name], rel=1e-6)
        assert multiple.ci[name] == pytest.approx(single.ci[name], rel=1e-4)
        assert abs(single.values[name] - data.truth[name]) <= single.ci[name]


def test_plain_layout_reads_rpm_and_rad_s(tmp_path):
    tyto = bench.thrust_stand("propulsor-tyto-synthetic.csv").frame
    plain = pd.DataFrame({"thrust_n": tyto.thrust, "torque_nm": tyto.torque, "speed_rpm": tyto.speed / bench.RPM})
    path = tmp_path / "plain.csv"
    plain.to_csv(path, index=False)
    assert np.allclose(bench.thrust_stand(path).frame.speed, tyto.speed)


@pytest.mark.parametrize("edit, message", [
    (lambda f: f.drop(columns="Torque (N·m)"), "missing columns {'torque'"),
    (lambda f: f.head(3), "3 complete rows"),
    (lambda f: f.assign(**{"Thrust (N)": -f["Thrust (N)"] - 5}), "column thrust"),
])
def test_bad_thrust_stand_files_are_named(tmp_path, edit, message):
    frame = edit(pd.read_csv(bench.resolve("propulsor-tyto-synthetic.csv"), comment="#"))
    frame.to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        bench.thrust_stand(tmp_path / "bad.csv")


def test_rpm_given_as_rad_s_is_caught(tmp_path):
    frame = pd.read_csv(bench.resolve("generator-ramp-synthetic.csv"), comment="#")
    frame.rename(columns={"speed_rpm": "speed_rad_s"}).to_csv(tmp_path / "ramp.csv", index=False)
    with pytest.raises(ValueError, match="column speed .* wrong unit"):
        bench.voltage_ramp(tmp_path / "ramp.csv")


def test_degenerate_excitation_names_the_parameter(tmp_path):
    frame = pd.read_csv(bench.resolve("generator-ramp-synthetic.csv"), comment="#")
    frame.assign(speed_rpm=3000.0 + frame.speed_rpm * 1e-3).to_csv(tmp_path / "flat.csv", index=False)
    with pytest.raises(ValueError, match="too little to identify generator.kv"):
        bench.fit_back_emf(bench.voltage_ramp(tmp_path / "flat.csv"), BASES["generator"])


def test_a_product_of_two_parameters_is_reported_unidentifiable():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    x = np.linspace(1, 2, 10)
    fit = least_squares.fit(least_squares.static(a * b * ca.DM(x), [a, b], 3 * x + 0.01 * np.sin(7 * x)),
                            ["a", "b"], [1.0, 2.0])
    assert not fit.ok and "a ~ b" in fit.unidentifiable
    with pytest.raises(ValueError, match=r"cannot identify \['a ~ b'\]"):
        fit.check()


def test_exact_and_finite_difference_jacobians_agree():
    data = bench.voltage_ramp("generator-ramp-synthetic.csv")
    exact = bench.fit_back_emf(data, BASES["generator"])
    parts, exposed = bench.plant_mod.expose({"generator": BASES["generator"]}, ["generator.kv"])
    residual = least_squares.static(bench.generator.back_emf(parts["generator"], ca.DM(data.frame.speed.to_numpy())),
                                    exposed.symbols, data.frame.voltage.to_numpy())
    fd = least_squares.fit(residual, exposed.names, exposed.values, jacobian="2-point")
    assert fd.values["generator.kv"] == pytest.approx(exact.values["generator.kv"], rel=1e-6)


def test_ocv_and_resistance_tables_within_ci_in_90_percent_of_nodes_and_seeds(tmp_path):
    base = BASES["battery"]
    ocv = synthetic.table_truth(base, "ocv_points", lambda s: 1 + 0.01 * np.sin(3 * s))
    res = synthetic.table_truth(base, "resistance_points", lambda s: 1.2 - 0.3 * s)
    at_truth = synthetic.apply(base, "battery", ocv)
    hits = []
    for seed in range(5):
        rested = bench.soc_table(write(tmp_path, "o.csv", synthetic.discharge(base, ocv, seed)))
        loaded = bench.soc_table(write(tmp_path, "r.csv", synthetic.discharge(base, {**ocv, **res}, 100 + seed,
                                                                            current=15.0)))
        hits += [bench.fit_ocv(rested, base).check().against(ocv)["truth_within_ci"],
                 bench.fit_resistance(loaded, at_truth).check().against(res)["truth_within_ci"]]
    assert np.mean(hits) >= 0.9


def test_resistance_fit_needs_the_current_column():
    with pytest.raises(ValueError, match="missing column current_a"):
        bench.fit_resistance(bench.BenchData(bench.resolve("generator-ramp-synthetic.csv"),
                                             pd.DataFrame({"soc": [0.1, 0.9], "voltage": [40.0, 48.0]}), (), {}),
                             BASES["battery"])


def test_interp_smooth_with_symbolic_table_values_equals_the_numeric_one():
    from hybriddesign.models import ops
    xp, fp, x = [0.0, 0.3, 1.0], np.array([3.5, 3.8, 4.15]), np.linspace(-0.1, 1.1, 7)
    nodes = ca.SX.sym("fp", 3)
    symbolic = ca.Function("f", [nodes], [ops.interp_smooth(ca.DM(x), xp, nodes)])
    assert np.allclose(np.asarray(symbolic(fp)).ravel(), ops.interp_smooth(x, xp, fp), rtol=1e-14, atol=0)
