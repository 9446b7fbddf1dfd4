"""The on-disk kernel cache: keys, hits, corrupt entries rebuilt, the automatic JIT choice."""

import casadi as ca
import numpy as np
import pytest

from hybriddesign.sim import cache
from hybriddesign.sim import simulate as sim


@pytest.fixture(autouse=True)
def empty_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.ENV, str(tmp_path / "kernels"))
    try:
        cache.compiler()
    except RuntimeError:
        pytest.skip("no C compiler")
    return tmp_path / "kernels"


def kernel(gain=2.0):
    x = ca.SX.sym("x", 2)
    return ca.Function("kernel", [x], [gain * ca.sin(x) + x[0] * x[1]])


def test_directory_follows_the_environment(empty_cache, monkeypatch):
    assert cache.directory() == empty_cache
    monkeypatch.delenv(cache.ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", "/somewhere")
    assert str(cache.directory()) == "/somewhere/hybriddesign"


def test_key_depends_on_expression_and_flags():
    assert cache.key(kernel()) == cache.key(kernel())
    assert cache.key(kernel()) != cache.key(kernel(3.0))
    assert cache.key(kernel(), ("-O2",)) != cache.key(kernel(), ("-O1",))


def test_miss_then_hit_with_the_same_values(empty_cache):
    fn = kernel()
    assert not cache.cached(fn)
    first, hit = cache.compiled(fn)
    assert not hit and cache.cached(fn)
    second, hit = cache.compiled(kernel())
    assert hit
    x = np.array([0.3, -1.2])
    np.testing.assert_array_equal(np.asarray(second(x)), np.asarray(fn(x)))
    assert not list(empty_cache.glob(".build-*"))  # no temporary left behind


@pytest.mark.parametrize("damage", ["library", "sidecar"])
def test_a_corrupt_entry_is_rebuilt_not_used(empty_cache, damage):
    fn = kernel()
    cache.compiled(fn)
    victim = next(empty_cache.glob("*.so" if damage == "library" else "*.json"))
    victim.write_bytes(b"garbage")
    assert not cache.cached(fn)
    rebuilt, hit = cache.compiled(fn)
    assert not hit and cache.cached(fn)
    np.testing.assert_array_equal(np.asarray(rebuilt([0.1, 0.2])), np.asarray(fn([0.1, 0.2])))


def test_jit_and_optimisation_level_are_chosen_from_horizon_and_cache():
    fn = kernel()
    text = fn.serialize()
    assert cache.choose_flags(fn, 10, text) is None  # short: the virtual machine is faster
    assert cache.choose_flags(fn, 10 ** 12, text) == ("-O1",)  # long: the fastest build pays
    cache.compiled(fn, ("-O0",))
    assert cache.choose_flags(fn, 10, text) == ("-O0",)  # cached: no compilation to pay
    assert cache.choose_flags(fn, 10 ** 12, text) == ("-O1",)  # unless a faster build repays its own


def test_one_kernel_serves_every_value_of_an_exposed_parameter():
    from hybriddesign import presets
    from hybriddesign.powertrain import topologies

    topo = topologies.battery_only(presets.load("battery", "tattu-6s-10000-25c"),
                                   presets.load("bus", "thesis-semiactive-24v"), parameters=("battery.capacity",))
    x0 = topo.steady_state({}, {"load_current": 10.0, "load_conductance": 0.0}, soc=0.8).states

    def run(capacity):
        return sim.simulate(topo.plant, x0, [], {"load_current": 10.0, "load_conductance": 0.0}, 1.0, step=0.01,
                            newton_iterations=2, jit=True, parameters={"battery.capacity": capacity})

    nominal = float(topo.plant.p0[0])
    first, second = run(nominal), run(0.5 * nominal)
    assert first.settings["kernel_cached"] is False and second.settings["kernel_cached"] is True
    drop = lambda r: r.frame["soc"].iloc[0] - r.frame["soc"].iloc[-1]  # noqa: E731
    assert drop(second) == pytest.approx(2.0 * drop(first), rel=1e-3)  # half the capacity, twice the SOC drop


def test_one_kernel_serves_every_gain_of_a_traced_pid():
    from hybriddesign.control.laws import pid_controller
    from hybriddesign.control.pid import PIDGains
    from hybriddesign.powertrain.plant import assemble

    plant = assemble("lag", ["y"], ["u"], ["load"], lambda x, u, d: ({"y": (u["u"] - x["y"] - d["load"]) / 0.05},
                                                                     {"y_out": x["y"]}))

    def run(kp, reference, jit):
        pid = pid_controller("pi", PIDGains(kp=kp, ti=0.1, td=0.01, tf=0.01, u_min=-5.0, u_max=5.0), 0.01,
                             "y_out", "u", reference=reference)
        return sim.simulate(plant, {"y": 0.0}, [pid], {"load": 0.5}, 1.0, step=0.01, newton_iterations=2, jit=jit)

    first, second = run(2.0, 1.0, True), run(0.5, 2.0, True)
    assert first.settings["kernel_cached"] is False and second.settings["kernel_cached"] is True
    assert first.settings["instructions"] == second.settings["instructions"] > 0
    assert 0 <= second.settings["kernel_cpu_s"] <= second.settings["run_cpu_s"]
    in_vm = run(0.5, 2.0, False)  # the same gains traced as inputs in the virtual machine
    np.testing.assert_allclose(second.frame.to_numpy(), in_vm.frame.to_numpy(), rtol=1e-12, atol=1e-12)
    assert second.frame["y"].iloc[-1] == pytest.approx(2.0, abs=0.05)  # the second set-point reached the kernel
    assert first.frame["y"].iloc[-1] == pytest.approx(1.0, abs=0.05)


def test_a_kernel_run_again_and_again_is_compiled_once_its_vm_time_pays_for_it():
    fn = kernel(5.0)
    text = fn.serialize()
    ops = fn.n_instructions()
    compile_s, _ = cache.BUILDS[("-O0",)]
    steps = 1000
    runs_to_pay = ops * compile_s / (steps * ops * (cache.VM_S_PER_OP - cache.BUILDS[("-O0",)][1]))
    choices = [cache.choose_flags(fn, steps, text) for _ in range(int(runs_to_pay) + 2)]
    assert choices[0] is None  # one run alone does not pay for a compilation
    assert choices[-1] == ("-O0",)
    assert choices.index(("-O0",)) in (int(runs_to_pay), int(runs_to_pay) + 1)
