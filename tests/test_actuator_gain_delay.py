"""``[actuators] gain``, ``delay``, ``delay_order`` (issue 12): validation, hash, the builder, families."""

import tomllib

import numpy as np
import pytest

from mmctl import model
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.errors import MmctlInputError
from mmctl.families import ScenarioFamily, parse_fields, split_field
from mmctl.scenario import bundled_scenarios, load_scenario, scenario_hash, scenario_to_toml
from mmctl.scenario.validation import parse_scenario

BASE = "orbit-circle-l0.5"


def _round_trip(s):
    return parse_scenario(tomllib.loads(scenario_to_toml(s)), source=s.source)


# ----------------------------------------------------------------------------- scenario fields and the hash


@pytest.mark.parametrize("defaults", [["actuators.gain=1"], ["actuators.gain=[1, 1, 1, 1]"], ["actuators.delay=0"],
                                      ["actuators.delay_order=8"], ["actuators.gain=1.0", "actuators.delay=0.0"]])
def test_the_defaults_do_not_enter_the_hash(defaults):
    plain = load_scenario(BASE)
    s = load_scenario(BASE, defaults)
    assert s.actuators is None  # every key at its default: no table, as before these keys existed
    assert scenario_hash(s) == scenario_hash(plain) and scenario_to_toml(s) == scenario_to_toml(plain)
    # with another key of the table set, the default keys are stored as None and not written
    sat = load_scenario(BASE, ["actuators.u_max=50"])
    s = load_scenario(BASE, ["actuators.u_max=50"] + defaults)
    assert (s.actuators.gain, s.actuators.delay, s.actuators.delay_order) == (None, None, None)
    assert scenario_hash(s) == scenario_hash(sat)
    assert "\ngain =" not in scenario_to_toml(s) and "delay" not in scenario_to_toml(s)


def test_no_bundled_scenario_sets_the_new_keys():
    # their hashes are those of before the keys existed: nothing new in the canonical TOML
    for name in bundled_scenarios():
        act = load_scenario(name).actuators
        assert act is None or (act.gain, act.delay, act.delay_order) == (None, None, None), name


def test_gain_is_stored_written_and_round_trips():
    s = load_scenario(BASE, ["actuators.gain=0.5"])
    assert s.actuators.gain == (0.5,) * 4 and s.actuators.gains == (0.5,) * 4
    assert "gain = [0.5, 0.5, 0.5, 0.5]" in scenario_to_toml(s)
    assert _round_trip(s) == s and scenario_hash(_round_trip(s)) == scenario_hash(s)
    assert scenario_hash(s) != scenario_hash(load_scenario(BASE))
    s4 = load_scenario(BASE, ["actuators.gain=[1, 1, 1, 0.25]"])
    assert s4.actuators.gain == (1.0, 1.0, 1.0, 0.25) and _round_trip(s4) == s4
    assert scenario_hash(s4) != scenario_hash(s)


def test_delay_is_stored_written_and_round_trips():
    s = load_scenario(BASE, ["actuators.delay=0.02", "actuators.delay_order=4"])
    assert (s.actuators.delay, s.actuators.delay_order, s.actuators.pade_order) == (0.02, 4, 4)
    assert _round_trip(s) == s
    assert load_scenario(BASE, ["actuators.delay=0.02"]).actuators.pade_order == 8


@pytest.mark.parametrize("override, field", [
    ("actuators.gain=0", "actuators.gain"),
    ("actuators.gain=-0.5", "actuators.gain"),
    ("actuators.gain=inf", "actuators.gain"),
    ("actuators.gain=nan", "actuators.gain"),
    ("actuators.gain=[1, 1, 1]", "actuators.gain"),
    ("actuators.gain=[1, 1, 0, 1]", "actuators.gain"),
    ("actuators.gain=true", "actuators.gain"),
    ("actuators.gain=\"x\"", "actuators.gain"),
    ("actuators.delay=-0.01", "actuators.delay"),
    ("actuators.delay=inf", "actuators.delay"),
    ("actuators.delay=[0.1]", "actuators.delay"),
    ("actuators.delay_order=0", "actuators.delay_order"),
    ("actuators.delay_order=4.0", "actuators.delay_order"),
    ("actuators.delay_order=33", "actuators.delay_order"),
])
def test_bad_values_name_the_field(override, field):
    with pytest.raises(MmctlInputError) as info:
        load_scenario(BASE, [override])
    assert info.value.field == field


def test_a_delay_with_a_rate_limit_is_chained_before_the_limiter():
    from mmctl.actuation import ActuatorChain, PadeDelay
    from mmctl.ratelimit import RateLimiter

    sc = load_scenario(BASE, ["actuators.rate_max=100", "actuators.delay=0.01", "actuators.delay_order=3"])
    loop = build_closed_loop(sc, delay_model="pade")
    assert isinstance(loop.dynamics, ActuatorChain)
    assert isinstance(loop.dynamics.first, PadeDelay) and loop.dynamics.first.order == 3
    assert isinstance(loop.dynamics.second, RateLimiter) and loop.dynamics.rate_max == (100.0,) * 4
    history = build_closed_loop(sc, delay_model="history")  # the delay-differential run's loop: the limiter alone
    assert isinstance(history.dynamics, RateLimiter)
    with pytest.raises(MmctlInputError) as info:
        build_closed_loop(sc)
    assert info.value.field == "actuators.delay"


# ----------------------------------------------------------------------------- the builder


def test_the_gain_scales_the_force_the_plant_receives():
    s0, s = load_scenario(BASE), load_scenario(BASE, ["actuators.gain=[1, 0.5, 2, 0.25]"])
    nominal, scaled = build_closed_loop(s0), build_closed_loop(s)
    assert scaled.actuator.gain == (1.0, 0.5, 2.0, 0.25) and not scaled.matched
    rng = np.random.default_rng(3)
    x = initial_state(s0, nominal) + 0.05 * rng.standard_normal((5, nominal.n_states))
    u0 = np.stack([nominal.signals(0.0, x)[f"u{i + 1}"] for i in range(4)], axis=-1)
    u = np.stack([scaled.signals(0.0, x)[f"u{i + 1}"] for i in range(4)], axis=-1)
    np.testing.assert_allclose(u, u0 * np.array([1.0, 0.5, 2.0, 0.25]), rtol=1e-13)
    # and the plant's acceleration is the forward dynamics (2.17) of that force
    vdot = scaled.vector_field(0.0, x)[..., 5:9]
    np.testing.assert_allclose(vdot, model.forward_dynamics(x[..., :5], x[..., 5:9], u, scaled.plant), rtol=1e-10, atol=1e-10)


def test_a_delay_is_not_approximated_silently():
    s = load_scenario(BASE, ["actuators.delay=0.03"])
    with pytest.raises(MmctlInputError) as info:
        build_closed_loop(s)
    assert info.value.field == "actuators.delay"
    assert "mmctl simulate" in info.value.message and "delay_model='history'" in info.value.message and "delay_model='pade'" in info.value.message
    with pytest.raises(MmctlInputError, match="delay_model"):
        build_closed_loop(s, delay_model="exact")


def test_the_pade_loop_of_a_delay():
    from mmctl.actuation import ActuatedLoop, PadeDelay

    s = load_scenario(BASE, ["actuators.delay=0.03", "actuators.delay_order=5", "actuators.gain=0.8"])
    loop = build_closed_loop(s, delay_model="pade")
    assert isinstance(loop, ActuatedLoop) and loop.point == "input"
    assert isinstance(loop.dynamics, PadeDelay) and (loop.dynamics.delay, loop.dynamics.order) == (0.03, 5)
    assert loop.loop.actuator.gain == (0.8,) * 4  # the static gain after the delay
    # all-pass, phase -omega d to high order at low omega d (an independent check of the realization)
    w = np.array([0.1, 1.0])
    np.testing.assert_allclose(loop.dynamics.frequency_response(w), np.exp(-1j * w * 0.03), atol=1e-12)
    # at rest (z the steady state of the current command) the delayed loop moves like the plain one
    plain = build_closed_loop(load_scenario(BASE, ["actuators.gain=0.8"]))
    x = initial_state(s, loop)
    np.testing.assert_allclose(loop.vector_field(0.0, x)[: plain.n_states], plain.vector_field(0.0, x[: plain.n_states]),
                               rtol=1e-10, atol=1e-10)
    # without a delay "pade" changes nothing
    assert build_closed_loop(load_scenario(BASE), delay_model="pade") == build_closed_loop(load_scenario(BASE))


def test_simulate_refuses_a_delay_scenario_in_one_line(tmp_path, capsys):
    from mmctl.cli import main

    rc = main(["simulate", BASE, "--set", "actuators.delay=0.03", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    if rc == 0:  # routed to the delay-differential simulator (another change): nothing to check here
        return
    assert rc == 2 and len(err) == 1 and "actuators.delay" in err[0], err


# ----------------------------------------------------------------------------- families


def test_split_and_parse_fields():
    assert split_field("actuators.gain[3]") == ("actuators.gain", 3)
    assert split_field("actuators.gain") == ("actuators.gain", None)
    assert parse_fields("actuators.gain[0], actuators.gain[3]") == ("actuators.gain[0]", "actuators.gain[3]")
    for bad in ("actuators.gain[-1]", "actuators.gain[x]", "actuators.gain[]", "actuators.gain[1", "actuators.gain,actuators.gain",
                "actuators.gain,actuators.gain[2]"):
        with pytest.raises(MmctlInputError) as info:
            parse_fields(bad)
        assert info.value.field == "--param", bad


def test_gain_families_all_and_one_element():
    whole = ScenarioFamily(BASE, parse_fields("actuators.gain"))
    assert whole.loop(0.3).actuator.gain == (0.3,) * 4
    assert whole.loop(1.0) == build_closed_loop(load_scenario(BASE))
    # element 3 (0-based: u4) only; the others keep the scenario's values (here set by --set)
    one = ScenarioFamily(BASE, parse_fields("actuators.gain[3]"), ("actuators.gain=[0.9, 0.8, 0.7, 0.6]",))
    assert one.loop(0.25).actuator.gain == (0.9, 0.8, 0.7, 0.25)
    assert ScenarioFamily(BASE, ("actuators.gain[0]",)).loop(0.5).actuator.gain == (0.5, 1.0, 1.0, 1.0)
    # u_max keeps its saturation on the other inputs
    sat = ScenarioFamily(BASE, ("actuators.u_max[2]",), ("actuators.u_max=40",))
    assert sat.loop(7.0).actuator.u_max == (40.0, 40.0, 7.0, 40.0)
    with pytest.raises(MmctlInputError) as info:
        whole.loop(0.0)
    assert info.value.field == "actuators.gain"


@pytest.mark.parametrize("fields", [("actuators.gain[4]",), ("robot.l1[0]",), ("gains.F_t[2]",), ("path.kind[0]",)])
def test_bad_indices_name_param(fields):
    with pytest.raises(MmctlInputError) as info:
        ScenarioFamily(BASE, fields)
    assert info.value.field == "--param"


def test_the_delay_family_keeps_one_phase_space():
    from mmctl.actuation import ActuatedLoop

    fam = ScenarioFamily(BASE, parse_fields("actuators.delay"))
    assert fam.ties_delay
    at0, at = fam.loop(0.0), fam.loop(0.04)
    assert isinstance(at0, ActuatedLoop) and isinstance(at, ActuatedLoop)
    assert at0.n_states == at.n_states == at0.n_base_states + 4 * 8
    assert (at0.dynamics.delay, at.dynamics.delay) == (0.0, 0.04)
    # delay 0: the Padé states are inert, the plain part moves like the plain loop (any z)
    plain = build_closed_loop(load_scenario(BASE))
    x = fam.initial_state(0.0)
    x[at0.n_base_states:] += 0.3
    np.testing.assert_allclose(at0.vector_field(0.0, x)[: plain.n_states], plain.vector_field(0.0, x[: plain.n_states]),
                               rtol=1e-12, atol=1e-12)
    assert ScenarioFamily(BASE, ("actuators.delay",), ("actuators.delay_order=3",)).loop(0.0).dynamics.order == 3
    limited = ScenarioFamily("orbit-circle-l0.5-rate-limit", ("actuators.delay",))
    chained0, chained1 = limited.loop(0.0), limited.loop(0.02)  # one layout along the family: Padé states, then the limiter
    assert chained0.n_states == chained1.n_states == plain.n_states + 4 * 8 + 4
    assert chained0.dynamics.rate_max == chained1.dynamics.rate_max == (200.0,) * 4


# ----------------------------------------------------------------------------- gain margins are relative


def test_gain_margins_are_relative_to_the_loops_own_gain(monkeypatch):
    from mmctl.analysis import margins

    seen = {}

    def fake(loop_of, p0, low, high, *, label, **kwargs):
        seen[label] = (loop_of, p0)
        return label

    monkeypatch.setattr(margins, "_margin_by_continuation", fake)
    s = load_scenario(BASE, ["actuators.gain=[0.5, 0.5, 0.5, 0.4]"])
    loop = build_closed_loop(s)
    out = margins.gain_margins(loop, initial_state(s, loop))
    assert out == ["all", "u1", "u2", "u3", "u4"]
    for label, (loop_of, p0) in seen.items():
        assert p0 == 1.0 and loop_of(1.0) == loop  # k = 1: the loop as given
    np.testing.assert_allclose(seen["all"][0](0.25).actuator.gain, (0.125, 0.125, 0.125, 0.1), rtol=1e-15)
    np.testing.assert_allclose(seen["u4"][0](0.25).actuator.gain, (0.5, 0.5, 0.5, 0.1), rtol=1e-15)
    np.testing.assert_allclose(seen["u1"][0](2.0).actuator.gain, (1.0, 0.5, 0.5, 0.4), rtol=1e-15)


def test_cli_continue_in_a_delay_takes_the_doubling_step_rule(tmp_path, capsys, monkeypatch):
    # the wiring only (the real continuation is tests/test_continuation_gain.py, slow): a family with a Padé
    # delay leaves its orbits' Magnus steps to Floquet's auto route (the norm rule refuses the Padé states, the
    # doubling rule then picks the steps; a fixed 512-step product failed the gates at Padé order 8)
    from mmctl.analysis import continuation
    from mmctl.cli import main

    seen = {}

    def capture(loop_of, p, x0, *, orbit_options=None, **kwargs):
        seen["loop"], seen["orbit_options"] = loop_of(p), orbit_options
        raise MmctlInputError("captured", "stop here")

    monkeypatch.setattr(continuation, "loop_family_orbits", capture)
    out = tmp_path / "d"
    rc = main(["continue", BASE, "--param", "actuators.delay", "--from", "0.03", "--to", "0.07", "--out", str(out)])
    assert rc == 2 and "captured" in capsys.readouterr().err
    fl = seen["orbit_options"].floquet
    assert fl.magnus_steps is None and fl.method == "auto" and fl.check_doubling
    assert seen["loop"].dynamics.delay == 0.03


def test_the_written_scenario_toml_round_trips(tmp_path):
    import json

    from mmctl.cli import main

    out = tmp_path / "o"
    sets = ["actuators.gain=[1, 0.5, 2, 0.25]", "actuators.u_max=1000", "sim.t_final=0.05", "sim.dt_output=0.01"]
    argv = ["simulate", BASE, "--out", str(out), "--quiet"]
    for item in sets:
        argv += ["--set", item]
    assert main(argv) == 0
    written = load_scenario(str(out / "scenario.toml"))
    s = load_scenario(BASE, sets)
    assert written.actuators == s.actuators and written.actuators.gain == (1.0, 0.5, 2.0, 0.25)
    assert scenario_hash(written) == scenario_hash(s) == json.loads((out / "manifest.json").read_text())["scenario_hash"]
