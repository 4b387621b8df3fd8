"""Every number is finite where it must be, and numeric extremes are located diagnostics.

Classes (issue #13, part "finite"): inf/NaN/huge numbers in any field (NS218),
ragged matrices (NS204), LIF constants float64 cannot compute (NS221), decoded
functions that are NaN or inf where they are evaluated (NS219), params that
shadow reserved names (NS220), YAML forms a spec never means (NS109), decoders
checked after the solve (NS301) and runs that record NaN (NS222).
"""

from __future__ import annotations

import importlib

import pytest

import nspec
from nspec.diagnostics import NSpecError

check_module = importlib.import_module("nspec.schema.check")

BASE = """\
nspec: 1
name: f
dt: {dt}
seed: {seed}
params: {{k: {k}}}
inputs:
  u: {{function: "{ufn}"}}
  c: {{value: {cval}}}
ensembles:
  a: {{n_neurons: 20, dimensions: 1, radius: {radius}, neuron: {{type: lif, tau_rc: {tau_rc}}}, max_rates: {rates}}}
  b: {{n_neurons: 20, dimensions: 1}}
connections:
  - {{from: u, to: a, synapse: {syn}}}
  - {{from: a, to: b, function: "{fn}", transform: {tr}}}
  - {{from: c, to: b}}
probes:
  bo: {{of: b, synapse: 0.01}}
"""
DEFAULTS = dict(dt=0.001, seed=0, k=1.0, ufn="sin(t)", cval=0.5, radius=1.0, tau_rc=0.02,
                rates="{uniform: [100, 200]}", syn=0.005, fn="x", tr=1.0)
LINE = {"dt": 3, "seed": 4, "k": 5, "ufn": 7, "cval": 8, "radius": 10, "tau_rc": 10, "rates": 10, "syn": 13,
        "fn": 14, "tr": 14}


def spec(**changes) -> str:
    return BASE.format(**{**DEFAULTS, **changes})


def errors(text: str) -> list[tuple[str, int]]:
    with pytest.raises(NSpecError) as info:
        nspec.loads(text, "f.yaml")
    return [(d.code, d.loc.line if d.loc else None) for d in info.value.diagnostics]


def test_base_spec_is_valid():
    nspec.loads(spec(), "f.yaml")


# --------------------------------------------------------------------------- NS218


@pytest.mark.parametrize("field, value", [
    ("dt", ".inf"), ("radius", ".inf"), ("tau_rc", ".inf"), ("rates", ".inf"), ("rates", "{uniform: [.nan, 200]}"),
    ("rates", "{uniform: [100, .inf]}"), ("syn", ".inf"), ("tr", ".nan"), ("tr", "[.nan]"), ("tr", "[[.inf]]"),
    ("cval", ".nan"), ("cval", "[0, .inf]"), ("k", ".nan"), ("k", "-.inf"), ("seed", ".inf"),
    ("radius", "1e999"), ("radius", "'exp(1000)'"), ("radius", "'k * 1e308 * 10'"), ("tr", "'sqrt(-1)'"),
    ("radius", "1" + "0" * 400), ("seed", "1" + "0" * 400), ("k", "1" + "0" * 400),
    ("radius", "1" + "0" * 5000),  # beyond Python's int-conversion limit: stopped in the loader
])
def test_ns218_non_finite_number_at_its_line(field, value):
    found = errors(spec(**{field: value}))
    assert ("NS218", LINE[field]) in found, found


def test_ns218_non_finite_param_is_reported_at_its_uses_too():
    found = errors(spec(k="1e300", radius="'k * k'"))
    assert found == [("NS218", LINE["radius"])]
    found = errors(spec(k=".inf", radius="'k + 1'"))
    assert ("NS218", LINE["k"]) in found and ("NS218", LINE["radius"]) in found


def test_ns218_robot_plugin_params():
    from nspec.robots import plugins
    from nspec.schema.models import Plugin

    cls = plugins.get("controller", "ideal_rover")
    params, diags = plugins.parse(cls, Plugin(type="ideal_rover", k_a=float("inf")), base=("robot", "controller"))
    assert params is None and [d.code for d in diags] == ["NS218"]


def test_dt_inf_no_longer_runs_zero_steps():
    assert ("NS218", 3) in errors(spec(dt=".inf"))


# --------------------------------------------------------------------------- NS204 ragged


@pytest.mark.parametrize("value", ["[[1, 2], [3]]", "[[1], [1, 2]]"])
def test_ns204_ragged_transform(value):
    assert errors(spec(tr=value)) == [("NS204", LINE["tr"])]


def test_ns204_ragged_eval_points():
    text = spec().replace("max_rates: {uniform: [100, 200]}", "eval_points: [[1], [2, 3]]")
    assert errors(text) == [("NS204", 10)]


# --------------------------------------------------------------------------- NS221


@pytest.mark.parametrize("tau_rc", ["1e-300", "1e-12"])
def test_ns221_tiny_tau_rc(tau_rc):
    assert errors(spec(tau_rc=tau_rc)) == [("NS221", 10)]


@pytest.mark.parametrize("rates", ["1e-300", "[0.5]", "{uniform: [1e-12, 200]}"])
def test_ns221_max_rates_whose_gain_underflows(rates):
    assert errors(spec(rates=rates)) == [("NS221", 10)]


def test_reasonable_lif_constants_pass():
    nspec.loads(spec(tau_rc="0.01", rates="{uniform: [5, 400]}"), "f.yaml")


def test_huge_reg_does_not_overflow():
    text = spec().replace('transform: 1.0}', 'transform: 1.0, solver: {reg: 1e300}}')
    art = nspec.compile(nspec.loads(text, "f.yaml"), "cpu", cache=False)
    assert art is not None


# --------------------------------------------------------------------------- NS219


@pytest.mark.parametrize("fn", ["sqrt(x)", "log(x - 2)", "exp(1000 * x)", "1 / x", "[x, log(-1 - x)]"])
def test_ns219_function_not_finite_over_the_ensemble(fn):
    assert errors(spec(fn=fn, tr="[[1, 1]]" if fn.startswith("[") else 1.0)) == [("NS219", LINE["fn"])]


def test_ns219_message_names_the_point():
    with pytest.raises(NSpecError) as info:
        nspec.loads(spec(fn="sqrt(x)"), "f.yaml")
    d = info.value.diagnostics[0]
    assert d.code == "NS219" and "NaN at x = -" in d.message and d.path == "connections[1].function"


def test_ns219_respects_the_radius_and_the_slice():
    nspec.loads(spec(fn="log(2 - x)"), "f.yaml")  # x stays inside radius 1
    assert errors(spec(fn="log(2 - x)", radius=3)) == [("NS219", LINE["fn"])]
    text = """\
nspec: 1
name: f
ensembles:
  a: {n_neurons: 20, dimensions: 2, radius: 1}
  b: {n_neurons: 20, dimensions: 1}
connections:
  - {from: "a[1]", to: b, function: "sqrt(1 - x)"}
  - {from: a, to: b, function: "sqrt(x[0] + 2)"}
  - {from: a, to: b, function: "sqrt(x[1])"}
"""
    assert errors(text) == [("NS219", 9)]


def test_ns219_function_of_t():
    assert errors(spec(ufn="exp(1000 * t)")) == [("NS219", LINE["ufn"])]
    assert errors(spec(ufn="1 / (t - 0.5)")) == [("NS219", LINE["ufn"])]
    nspec.loads(spec(ufn="1 / t"), "f.yaml")  # the first step is at t = dt


def test_ns219_finite_functions_pass():
    for fn in ("x ** 2", "sqrt(abs(x))", "log(x + 2)", "exp(x)", "where(x > 0, x, 0)"):
        nspec.loads(spec(fn=fn), "f.yaml")


# --------------------------------------------------------------------------- NS220


@pytest.mark.parametrize("name", ["t", "x", "pi", "e", "sin", "norm"])
def test_ns220_param_shadows_reserved_name(name):
    text = spec().replace("params: {k: 1.0}", f"params: {{k: 1.0, {name}: 2}}")
    found = errors(text)
    assert found == [("NS220", 5)]


def test_ns220_points_at_the_key():
    with pytest.raises(NSpecError) as info:
        nspec.loads(spec().replace("params: {k: 1.0}", "params: {k: 1.0, t: 2}"), "f.yaml")
    d = info.value.diagnostics[0]
    assert (d.loc.line, d.loc.col) == (5, 18) and d.path == "params.t"


# --------------------------------------------------------------------------- NS109 YAML forms


@pytest.mark.parametrize("value", ["2001-12-14", "2001-12-14 10:00:00", "1:30", "0b101", "017", "=", "190:20:30.15"])
def test_ns109_yaml_forms_a_spec_never_means(value):
    assert errors(spec(seed=value)) == [("NS109", 4)]


@pytest.mark.parametrize("value, expected", [("'2001-12-14'", None), ("0x1f", 31), ("1_000", 1000), ("0", 0)])
def test_quoted_and_plain_decimal_forms_still_work(value, expected):
    if expected is None:  # quoted, it is a string: an expression 2001 - 12 - 14 in a numeric field...
        text = spec().replace("name: f", f"name: {value}")
        assert nspec.loads(text, "f.yaml").spec.name == "2001-12-14"
    else:
        assert nspec.loads(spec(seed=value), "f.yaml").spec.seed == expected


# --------------------------------------------------------------------------- NS301 and NS222


def test_ns301_non_finite_decoders_after_the_solve(monkeypatch):
    monkeypatch.setattr(check_module.Checker, "check_finite_at", lambda *a, **k: None)  # skip the early check
    ls = nspec.loads(spec(fn="sqrt(x)"), "f.yaml")
    with pytest.raises(NSpecError) as info:
        nspec.compile(ls, "cpu", cache=False)
    assert [(d.code, d.loc.line) for d in info.value.diagnostics] == [("NS301", 14)]


NAN_RUN = """\
nspec: 1
name: nanrun
inputs:
  c: {value: -1}
nodes:
  n: {dimensions: 1, function: "log(x)"}
ensembles:
  a: {n_neurons: 20, dimensions: 1}
connections:
  - {from: c, to: n}
  - {from: n, to: a}
probes:
  a_out: {of: a, synapse: 0.01}
  n_out: {of: n}
"""


def test_ns222_run_that_records_nan_names_probe_and_step():
    art = nspec.compile(nspec.loads(NAN_RUN, "nan.yaml"), "cpu", cache=False)
    with pytest.raises(NSpecError) as info:
        art.simulator().run(0.02)
    d = info.value.diagnostics[0]
    assert (d.code, d.loc.line, d.path) == ("NS222", 14, "probes.n_out") and "step 1" in d.message


def test_finite_run_passes():
    art = nspec.compile(nspec.loads(spec(), "f.yaml"), "cpu", cache=False)
    data = art.simulator().run(0.02)
    assert len(data["t"]) == 20


# --------------------------------------------------------------------------- extremes that were tracebacks


def test_infinite_literal_in_an_expression_is_ns234():
    assert errors(spec(radius="'2 * 1e400'")) == [("NS234", LINE["radius"])]
    assert errors(spec(fn="x * 1e999")) == [("NS234", LINE["fn"])]


def test_huge_exponent_of_a_param_is_ns218():
    text = spec(radius="'(k + 1e10) ** 64'")
    assert errors(text) == [("NS218", LINE["radius"])]


@pytest.mark.parametrize("value", ["1e300", "'2 ** 64'", str(2**63)])
def test_integer_beyond_64_bits_is_ns221(value):
    text = spec().replace("  c: {value: 0.5}", f"  h: {{host: {value}}}")
    assert errors(text) == [("NS221", 8)]


def test_ns301_gains_that_underflow_at_build(monkeypatch):
    from nspec.kinds.neurons import lif

    monkeypatch.setattr(lif, "MAX_LIF_RATIO", 1e9)  # skip the early check
    ls = nspec.loads(spec(rates="[0.5]"), "f.yaml")
    with pytest.raises(NSpecError) as info:
        nspec.compile(ls, "cpu", cache=False)
    assert [(d.code, d.loc.line) for d in info.value.diagnostics] == [("NS301", 10)]


def chain(n: int, loop: bool = False) -> str:
    text = "nspec: 1\nname: chain\ninputs:\n  u: {value: 0.5}\nnodes:\n"
    text += "".join(f"  n{i}: {{dimensions: 1}}\n" for i in range(n))
    first = f"n{n - 1}" if loop else "u"
    text += f"connections:\n  - {{from: {first}, to: n0, synapse: null}}\n"
    text += "".join(f"  - {{from: n{i}, to: n{i + 1}, synapse: null}}\n" for i in range(n - 1))
    return text + f"probes:\n  p: {{of: n{n - 1}}}\n"


def test_long_same_step_chain_validates_without_recursion():
    nspec.loads(chain(3000), "chain.yaml")
    assert [code for code, _ in errors(chain(3000, loop=True))] == ["NS205"]


def test_long_same_step_chain_compiles_and_runs_without_recursion():
    n = 1050  # beyond Python's recursion limit (1000); fold_linear is quadratic in it, so not many more
    art = nspec.compile(nspec.loads(chain(n), "chain.yaml"), "cpu", cache=False)
    assert art.simulator().run(0.002)["p"][-1, 0] == pytest.approx(0.5)


def test_a_specific_error_hides_only_the_other_union_members():
    text = "nspec: 1\nname: a\nensembles:\n  a: {n_neurons: 10, dimensions: 1}\nconnections:\n" \
           "  - {from: a, synapse: .inf, transform: [[1], [2, 3]]}\n"
    assert sorted(errors(text)) == [("NS111", 6), ("NS204", 6), ("NS218", 6)]


def test_ns109_at_every_place_it_occurs():
    text = spec(seed="2001-12-14").replace("name: f", "name: 2001-12-14")
    assert sorted(errors(text)) == [("NS109", 2), ("NS109", 4)]


def test_ns219_uses_explicit_eval_points_and_survives_wrong_shapes():
    text = spec().replace("max_rates: {uniform: [100, 200]}", "eval_points: [[0.5], [0.25]]")
    nspec.loads(text.replace('function: "x"', 'function: "sqrt(x)"'), "f.yaml")  # only x >= 0 is evaluated
    bad = text.replace("[[0.5], [0.25]]", "[[0.5, 1], [0.25, 1]]").replace('function: "x"', 'function: "sqrt(x)"')
    assert errors(bad) == [("NS204", 10), ("NS219", 14)]  # scattered points instead
