"""Regression tests of the semi-active reproductions (thesis sec. 5.4, fig. 5.9 and 5.10).

Each study runs once on its ready-made config (defaults, with the sensitivity table)
and its figures are held against the thesis where the model gets close, and against
the model's own value (tight tolerance) with the gap stated where it does not. Around
them: analytic checks of the pieces (droop of the converter bank, the inverse of the
diode/limit, the battery-diode onset, power balance of the new bus-side topology).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.control import loops
from hybriddesign.sim.simulate import Event
from hybriddesign.studies import config
from hybriddesign.studies.kinds import semi_active as sa
from hybriddesign.studies.registry import RunContext

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _run(name):
    study = config.load(STUDIES / f"{name}.toml").study
    function = {"reproduce_buck_cascade": sa.reproduce_buck_cascade,
                "reproduce_load_sharing": sa.reproduce_load_sharing}[study.kind]
    return study, function(study, RunContext())


@pytest.fixture(scope="module")
def buck():
    return _run("reproduce_buck_cascade")


@pytest.fixture(scope="module")
def sharing():
    return _run("reproduce_load_sharing")


# -- fig. 5.9 ---------------------------------------------------------------------------


def test_buck_cascade_recovers_within_the_thesis_time(buck):
    """Thesis fig. 5.9: "output voltage recovery within 2.5 ms"; an upper bound, held as one.

    Recovery is the return to within 10 % of the dip (module doc); at the model's
    0.86 ms there is a wide margin, and it stays within 2.5 ms for every 0.5x/2x
    variant of the assumed lags.
    """
    _, result = buck
    m = result.metrics
    assert 0 < m["recovery_s"] < 2.5e-3
    assert result.tables["sensitivity"]["recovery_s"].max() < 2.5e-3


def test_buck_cascade_dip_is_the_models_not_the_thesis(buck):
    """Thesis: 0.9 V dip (3.75 %). The model gives 0.533 V (2.22 %) with the rig preset's
    physical lags: 41 % below the thesis (gap stated in the study note and the report).
    Held to 2 % (the radau2 step of one controller sample with 4 sub-steps resolves it
    to about 0.1 %). The 0.5x/2x table brackets 0.46-0.69 V: no single assumed lag
    within a factor 2 reaches 0.9 V.
    """
    _, result = buck
    assert result.metrics["voltage_dip_v"] == pytest.approx(0.533, rel=0.02)
    dips = result.tables["sensitivity"]["voltage_dip_v"]
    assert 0.4 < dips.min() and dips.max() < 0.9


def test_buck_cascade_settles_on_the_reference_with_the_load_carried(buck):
    """Integral action: v_out back at 24 V (1 mV) and i_L = 20 A (0.01 A) at the end of the
    record; the current reference stays inside the 25 A limit on the way."""
    study, result = buck
    f = result.tables["response"]
    assert f["output_voltage"].iloc[-1] == pytest.approx(study.options.reference_v, abs=1e-3)
    assert f["inductor_current"].iloc[-1] == pytest.approx(20.0, abs=1e-2)
    assert f["current_reference"].max() <= study.hardware["converter"].current_limit + 1e-9


def test_buck_cascade_gains_are_the_damping_optimum_design(buck):
    """The reported gains are those of ``buck_cascade_pi`` on the rig's lags (exact),
    and the voltage loop's T_e is the current loop's plus the voltage-side lags over D2 D3."""
    study, result = buck
    conv, rig = study.hardware["converter"], study.hardware["rig"]
    design = loops.buck_cascade_design(conv, rig, (0.5, 0.5))
    m = result.metrics
    assert m["current_loop_gain_per_a"] == pytest.approx(design.current.gain, rel=1e-12)
    assert m["voltage_loop_gain_a_per_v"] == pytest.approx(design.voltage.gain, rel=1e-12)
    t_sum = design.current.equivalent_time + rig.voltage_sensor_lag + rig.sample_time / 2
    assert m["voltage_loop_equivalent_time_s"] == pytest.approx(t_sum / 0.25, rel=1e-12)
    # eq. 5.30-5.32: K_R = C / (D2 T_e)
    assert m["voltage_loop_gain_a_per_v"] == pytest.approx(conv.capacitance / (0.5 * t_sum / 0.25), rel=1e-12)


def test_buck_cascade_best_explanation_passes_the_recovery_check(buck):
    """At the best explanation (all four rig lags x 1.70, the joint candidate, which is
    ``BuckCascadeRig.scaled_lags``) the dip is the thesis' 0.9 V; the recovery there, 1.49 ms,
    is an independent check against the thesis' "within 2.5 ms" and passes it."""
    study, result = buck
    m = result.metrics
    factor = result.tables["explain"].set_index("name").factor[m["best_parameter"]]
    assert factor == pytest.approx(1.70, rel=0.01)
    assert m["recovery_s"] < m["best_recovery_s"] < 2.5e-3
    again = sa.run_buck_cascade(study.hardware["converter"], study.hardware["rig"].scaled_lags(factor), study.options)
    assert study.options.reference_v - again[0].frame.output_voltage_output.min() == pytest.approx(
        m["best_voltage_dip_v"], rel=1e-9)
    assert result.tables["best_response"].output_voltage_output.min() == pytest.approx(
        again[0].frame.output_voltage_output.min(), rel=1e-12)


# -- fig. 5.10 ----------------------------------------------------------------------------


def test_fig_5_9_candidate_explanations(buck):
    """The candidates of finding 4 and the sample time are each fitted to the 0.9 V dip: the
    voltage-loop lags together reach it at a physical 27 us voltage-sensor lag (1.7 x the
    preset's, regression 3 %), the sample time alone at 32 us (3.7 x, still physical: a cascade
    sampled at a third of the switching frequency), the capacitor ESR only at 43 mOhm (about
    0.9 V / 20 A, beyond 5-20 mOhm capacitors). The smallest physical change, the lags, is best."""
    m = buck[1].metrics
    assert m["best_parameter"].startswith("rig.voltage_sensor_lag") and m["best_reproduced"] == m["thesis_numbers"] == 1
    assert m["best_value"] == pytest.approx(2.72e-5, rel=0.03)
    assert m["best_voltage_dip_v"] == pytest.approx(0.9, rel=2e-3)
    table = buck[1].tables["explain"].set_index("name")
    assert table.value["converter.capacitor_esr"] == pytest.approx(43.3e-3, rel=0.03)
    assert not table.physical["converter.capacitor_esr"] and table.reproduced["converter.capacitor_esr"] == 1
    assert table.value["rig.sample_time"] == pytest.approx(32.5e-6, rel=0.03) and table.physical["rig.sample_time"]


def test_esr_drop_and_capacitive_dip_do_not_add(buck):
    """Finding 5 of fig. 5.9 checked on the model: the ESR drop ESR dI is there at the step (the
    terminal voltage v_C + ESR (i_L - i_load), the right sign), but the capacitive dip bottoms
    where the capacitor current, hence the ESR drop, is zero; so the dip is near the larger of
    the two and a physical ESR lowers it (the inductor and the sensor see the drop at once)."""
    study = buck[0]
    opt, conv, rig = study.options, study.hardware["converter"], study.hardware["rig"]
    step = opt.load_after_a - opt.load_before_a

    def dip_and_first_drop(esr):
        frame = sa.run_buck_cascade(conv.replace(capacitor_esr=esr), rig, opt)[0].frame
        after = frame.output_voltage_output[frame.index >= opt.t_step_s]
        return opt.reference_v - after.min(), opt.reference_v - after.iloc[0]

    free, _ = dip_and_first_drop(0.0)
    for esr in (10e-3, 20e-3):
        dip, first = dip_and_first_drop(esr)
        assert first == pytest.approx(esr * step, rel=0.02)
        assert max(esr * step, 0.8 * free) <= dip < free
    dip, first = dip_and_first_drop(40e-3)
    assert dip == pytest.approx(40e-3 * step, rel=0.06) and dip > free


def test_capacitor_esr_is_zero_by_default_and_enters_the_terminal_voltage():
    """ESR 0 gives eq. 3.107-3.111 exactly; with ESR the terminal voltage carries ESR (i_L - i_load)."""
    from hybriddesign import presets
    from hybriddesign.models import dcdc
    conv = presets.load("dcdc", "ap-d5830a")
    assert conv.capacitor_esr == 0.0 and dcdc.buck_output_voltage(conv, 20.0, 24.0, 0.0) == 24.0
    assert dcdc.buck_output_voltage(conv.replace(capacitor_esr=0.01), 0.0, 24.0, 20.0) == pytest.approx(23.8)


def test_small_signal_dip_is_the_droop_of_the_converter_bank(sharing):
    """Model: each converter is a stiff voltage (eq. 4.8) behind R_o + r_d, so the 20 A step
    first drops the bus by dI (R_o + r_d) / n = 0.1325 V before the PI acts (T_e = 3.4 ms).
    Held to 1.5 % of that droop (radau2 at 4 sub-steps of 62.5 us resolves it to 0.1 %).
    Thesis: 0.75 V, 5.7 x larger: not reproduced (a droop that large needs
    R_o + r_d = 150 mOhm per converter); stated in the note and the report.
    """
    study, result = sharing
    conv, bus = study.hardware["converter"], study.hardware["bus"]
    droop = 20.0 * (conv.output_resistance + bus.diode_resistance) / 4
    assert result.metrics["small_voltage_dip_v"] == pytest.approx(droop, rel=0.015)
    # the bus stays above the 23.3 V onset: the battery diode does not conduct (thesis: it does, briefly)
    assert result.metrics["small_voltage_min_v"] > study.options.battery_onset_v
    assert result.metrics["small_battery_current_max_a"] < 1e-6


def test_small_signal_recovery_and_settling_are_the_models(sharing):
    """Thesis: recovery 15 ms, settling within 50 ms. Model (bands 10 % and 2 % of the dip):
    4.0 ms and 19.75 ms, held to one simulation step (0.25 ms). Both are faster than the
    thesis; the ratio settling/recovery (4.9) is of the thesis' order (3.3). Settling stays
    within the thesis' 50 ms for every 0.5x/2x variant."""
    _, result = sharing
    m = result.metrics
    assert m["small_recovery_s"] == pytest.approx(4.0e-3, abs=0.25e-3)
    assert m["small_settling_s"] == pytest.approx(19.75e-3, abs=0.25e-3)
    assert result.tables["sensitivity"]["small_settling_s"].max() < 50e-3


def test_droop_fit_reaches_the_battery_diode_onset(sharing):
    """With R_o fitted to the 0.75 V droop (148.5 mOhm, by the formula: exact) the bus reaches
    the 23.3 V onset and the battery conducts briefly, as the thesis describes; the diode
    clamps the dip at 0.714 V (held to 1 %). Recovery and settling move by under 1 ms: the
    thesis' 15 ms / 50 ms are not explained by the droop."""
    study, result = sharing
    m = result.metrics
    assert m["fit_output_resistance_mohm"] == pytest.approx(0.75 * 4 / 20 * 1e3 - 1.5, rel=1e-12)
    assert m["fit_small_voltage_dip_v"] == pytest.approx(0.714, rel=0.01)
    assert m["fit_small_voltage_min_v"] < study.options.battery_onset_v
    assert m["fit_small_battery_current_max_a"] > 0.5
    assert abs(m["fit_small_recovery_s"] - m["small_recovery_s"]) < 1e-3
    assert abs(m["fit_small_settling_s"] - m["small_settling_s"]) < 1e-3


def test_fig_5_10a_best_explanation_is_the_filtered_reference_lag(sharing):
    """Of the parameters fitted to the 15 ms recovery, neither T_eu nor T_dc alone reaches it; both
    together at T_eu about 10 ms (the converter's lag behind its low-pass filtered reference)
    reproduce recovery and settling (two of the three numbers, physical). The dip stays the
    droop (0.13 V), whatever the lags: the thesis' 0.75 V bottoms at the battery diode onset."""
    study, result = sharing
    m = result.metrics
    assert m["best_parameter"] == "converter.time_constant+rig.sensor_lag"
    assert m["best_reproduced"] == 2 and m["thesis_numbers"] == 3
    assert m["best_value"] == pytest.approx(10e-3, rel=0.05)
    assert m["best_small_recovery_s"] == pytest.approx(15e-3, rel=2e-3)
    assert m["best_small_settling_s"] == pytest.approx(50e-3, rel=0.25)
    assert m["best_small_voltage_dip_v"] == pytest.approx(m["small_voltage_dip_v"], rel=1e-6)
    assert study.options.reference_v - study.options.battery_onset_v == pytest.approx(0.75, rel=0.1)
    table = result.tables["explain"].set_index("name")
    assert table.reproduced["converter.time_constant"] == 0 and table.reproduced["rig.sensor_lag"] == 0
    # the sample time alone reaches 15 ms at 4 ms (physical), but the loop then rings: no settling
    assert table.value["rig.sample_time"] == pytest.approx(4e-3, rel=0.05) and table.reproduced["rig.sample_time"] == 1
    assert table.small_settling_s.isna()["rig.sample_time"]


def _primary(study):
    hw, opt = dict(study.hardware), study.options.model_copy(update={"converter_model": "primary"})
    return hw, opt, sa.sharing_topology(hw, opt)


def test_primary_level_steady_state_is_the_lag_models(sharing):
    """At a steady state the primary-level converter (its own cascade, integral action) holds its
    capacitor at the reference and carries its share in the inductor; the bus is where the lag
    model (eq. 4.8) puts it, both being the reference behind R_o and the diode."""
    hw, opt, primary = _primary(sharing[0])
    lag = sa.sharing_topology(hw, opt.model_copy(update={"converter_model": "lag"}))
    n, ref = opt.n_converters, 24.6
    refs = {f"converter_ref_{k}": ref for k in range(1, n + 1)}
    load = {"load_current": 40.0, "load_conductance": 0.0}
    guess = sa.converter_guess(hw, n, ref, 10.0)
    points = [t.steady_state(refs, load, soc=0.5, guess={**{k: v for k, v in guess.items() if k in t.plant.states},
                                                         "v_dc": 24.0}) for t in (primary, lag)]
    assert points[0].outputs["bus_voltage"] == pytest.approx(points[1].outputs["bus_voltage"], abs=1e-6)
    for k in range(1, n + 1):
        assert points[0].states[f"v_converter_{k}"] == pytest.approx(ref, abs=1e-9)
        assert points[0].states[f"inductor_current_{k}"] == pytest.approx(10.0, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_primary_level_power_balance_closes_at_random_states(sharing, data):
    """Input power D i_L v_in = losses + stored (L, C, bus) + load at any state of the primary level."""
    topo = _primary(sharing[0])[2]
    ranges = {"inductor_current": (-5.0, 30.0), "v_converter": (18.0, 30.0), "voltage_integral": (0.0, 25.0),
              "current_integral": (0.0, 1.0), "v_dc": (15.0, 28.0), "soc": (0.0, 1.0), "v1": (-0.3, 0.3),
              "converter_ref": (18.0, 30.0), "load_current": (-5.0, 80.0), "load_conductance": (0.0, 1.0),
              "load_power": (0.0, 1000.0)}
    draw = lambda names: {n: data.draw(st.floats(*ranges[re.sub(r"_\d+$", "", n)])) for n in names}  # noqa: E731
    residual, scale = topo.balance(draw(topo.plant.states), draw(topo.plant.inputs), draw(topo.plant.disturbances))
    assert abs(residual) <= 1e-6 * scale


def test_fig_5_10a_primary_level_converter_model(sharing):
    """Fig. 5.10a with each converter at the primary level (the thesis' validation model): the
    20 A step dips 0.259 V, about twice the lag model's droop (each converter's voltage loop
    sags under its 5 A share), and recovers in 1.25 ms, settles in 4.2 ms: faster than the lag
    model, whose T_eu = 2 ms the converters' own cascade (T_e = 0.33 ms) undercuts. Regression
    2 %; the step is converged (16 steps per sample against 64: 0.1 %, checked once by hand).
    Neither model gives the thesis' 0.75 V; its 15 ms / 50 ms need the filtered reference."""
    m = sharing[1].metrics
    assert m["primary_small_voltage_dip_v"] == pytest.approx(0.259, rel=0.02)
    assert m["primary_small_voltage_dip_v"] > 1.8 * m["small_voltage_dip_v"]
    assert m["primary_small_recovery_s"] == pytest.approx(1.25e-3, rel=0.1)
    assert m["primary_small_settling_s"] == pytest.approx(4.2e-3, rel=0.05)
    assert m["primary_small_settling_s"] < m["small_settling_s"]


def test_large_signal_converters_at_their_joint_limit_and_battery_takes_the_rest(sharing):
    """Thesis fig. 5.10b: converters at the joint 100 A limit, the battery supplies the rest
    (20 A there from no load; here 22 A from the 2 A base load). Held to 0.05 A: the smooth
    limit is exact far above I_max, and the record is settled."""
    study, result = sharing
    m = result.metrics
    assert m["large_converter_current_a"] == pytest.approx(100.0, abs=0.05)
    expected = study.hardware["rig"].base_load + study.options.large_step_a - 100.0
    assert m["large_battery_current_a"] == pytest.approx(expected, abs=0.05)
    assert m["large_reference_v"] == pytest.approx(study.hardware["rig"].reference_max, abs=1e-6)


def test_large_signal_steady_state_error_near_the_thesis(sharing):
    """Thesis: 1.1 V (4.6 %). Model: 1.04 V; held to 10 % of the thesis value. Not an
    independent check: the battery SoC comes from the thesis' 23.3 V onset and the pack
    resistance in its preset was chosen from this figure. The polarisation branch (20 s)
    has barely charged in the 0.1 s record; at the equilibrium with it charged (R_1 i_b
    = 0.13 V more) the error is 1.17 V, also within 10 %."""
    _, result = sharing
    assert result.metrics["large_steady_state_error_v"] == pytest.approx(1.1, rel=0.10)
    assert result.metrics["large_steady_state_error_pct"] == pytest.approx(4.6, rel=0.10)
    assert result.metrics["large_equilibrium_error_v"] == pytest.approx(1.1, rel=0.10)
    assert result.metrics["large_equilibrium_error_v"] > result.metrics["large_steady_state_error_v"]


def test_sensitivity_table_has_every_assumption_at_both_factors(buck, sharing):
    for (_, result), assumed in ((buck, sa.BUCK_ASSUMED), (sharing, sa.SHARING_ASSUMED)):
        table = result.tables["sensitivity"]
        assert sorted(table["parameter"].unique()) == sorted(p.label for p in assumed)
        assert sorted(table["factor"].unique()) == [0.5, 2.0]
        assert table.drop(columns=["parameter", "unit"]).notna().all().all()


# -- event policy -------------------------------------------------------------------------


def _stopping(monkeypatch, when):
    """``sa.simulate`` whose runs for which ``when(profile)`` holds end in an event at 1 ms."""
    real = sa.simulate

    def simulate(plant, x0, controllers, profile, *args, **kwargs):
        result = real(plant, x0, controllers, profile, *args, **kwargs)
        if when(profile):
            result.events.append(Event(1e-3, "non_finite", "inductor_current is NaN"))
        return result

    monkeypatch.setattr(sa, "simulate", simulate)


def test_a_buck_run_that_ends_in_an_event_is_recorded_not_raised(monkeypatch):
    """Event policy (studies.common): the figures give way to the event, the fit reports it."""
    _stopping(monkeypatch, lambda profile: True)
    study = config.load(STUDIES / "reproduce_buck_cascade.toml").study
    study = dataclasses.replace(study, options=study.options.model_copy(update={"sensitivity_factors": []}))
    result = sa.reproduce_buck_cascade(study, RunContext())
    m = result.metrics
    assert m["event"] == "non_finite at 0.001 s: inductor_current is NaN" and m["event_time_s"] == 1e-3
    assert "voltage_dip_v" not in m and "voltage_dip_pct" not in m and "best_parameter" not in m
    assert "gave no voltage_dip_v" in result.tables["explain"].error[0]
    assert result.notes[0].startswith("The run stopped")


def test_a_load_sharing_step_that_ends_in_an_event_keeps_the_other_steps_figures(monkeypatch):
    _stopping(monkeypatch, lambda profile: profile["load_current"](1.0) > 100.0)  # the large step only
    study = config.load(STUDIES / "reproduce_load_sharing.toml").study
    options = study.options.model_copy(update={"sensitivity_factors": [], "fit_to_thesis": False})
    m = sa.reproduce_load_sharing(dataclasses.replace(study, options=options), RunContext()).metrics
    assert m["large_event"].startswith("non_finite at 0.001 s") and "large_steady_state_error_v" not in m
    assert "large_steady_state_error_pct" not in m and m["small_voltage_dip_v"] > 0


@pytest.mark.parametrize("name", ["reproduce_buck_cascade", "reproduce_load_sharing"])
def test_fixed_newton_iterations_match_the_rootfinder(name):
    """The unrolled (compilable) Newton step against CasADi's rootfinder on each study's run (for the
    bus, the large step: the battery diode switches on). Measured: 6e-12 V and 2e-10 A (buck, 2
    iterations), 5e-13 A (bus, 3); residuals 1e-16 to 2e-16, held at 1e-12 and 1e-9 of the signal."""
    study = config.load(STUDIES / f"{name}.toml").study

    def run(iterations):
        opt = study.options.model_copy(update={"newton_iterations": iterations})
        if name == "reproduce_buck_cascade":
            return sa.run_buck_cascade(study.hardware["converter"], study.hardware["rig"], opt)[0]
        return sa.run_load_sharing(dict(study.hardware), opt, opt.large_step_a)[0]

    fixed, reference = run(study.options.newton_iterations or 3), run(None)
    assert fixed.settings["newton_iterations"] and reference.settings["newton_iterations"] is None
    assert not fixed.events and not reference.events and fixed.frame.shape == reference.frame.shape
    assert fixed.settings["residual_max"] < 1e-12
    scale = 1.0 + reference.frame.abs().max()
    assert ((fixed.frame - reference.frame).abs().max() <= 1e-9 * scale).all()


def test_a_fixed_newton_step_that_does_not_converge_ends_the_run():
    """One iteration is too few at the load step (measured: scaled residual 3.6e-3): an event, not silent."""
    study = config.load(STUDIES / "reproduce_load_sharing.toml").study
    opt = study.options.model_copy(update={"newton_iterations": 1})
    result = sa.run_load_sharing(dict(study.hardware), opt, opt.large_step_a)[0]
    assert [e.kind for e in result.events] == ["step_residual"] and result.events[0].time == opt.t_step_s
    assert result.settings["residual_max"] > 1e-6
