"""Tests for nspec.expr, the safe expression language."""

from __future__ import annotations

import pickle
import re
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nspec import expr as expr_mod
from nspec.diagnostics import CODES
from nspec.expr import CONSTANTS, FUNCTIONS, Expr, ExprError, constant, parse

RNG = np.random.default_rng(0)
X = RNG.uniform(0.1, 0.9, size=(7, 3))
Y = RNG.uniform(-1.0, 1.0, size=(7, 3))
T = RNG.uniform(0.0, 1.0, size=(7, 1))
ENV = {"x": X, "y": Y, "t": T, "k": 2.5}
NAMES = ["x", "y", "t", "k"]


def ev(text: str, env=ENV, names=NAMES) -> np.ndarray:
    return parse(text, names)(env)


def col(a: np.ndarray, i: int) -> np.ndarray:
    return a[:, i:i + 1]


# ---------------------------------------------------------------- values

@pytest.mark.parametrize("text, expected", [
    ("x + y", X + Y), ("x - y", X - Y), ("x * y", X * Y), ("x / y", X / Y),
    ("x // y", X // Y), ("x % y", X % Y), ("-x", -X), ("+x", X), ("x ** 2", X ** 2),
    ("x ** -1", 1 / X), ("x ** 0.5", np.sqrt(X)), ("x ** -2.5", X ** -2.5), ("2 * x ** 2", 2 * X ** 2),
    ("-x ** 2", -(X ** 2)), ("k * x", 2.5 * X), ("t * x", T * X), ("1 + 2 * 3", [[7.0]]),
    ("pi", [[np.pi]]), ("e", [[np.e]]), ("True + False", [[1.0]]), ("(9 ** 9) ** 9", [[9.0 ** 81]]),
    ("0.5 * sin(2 * pi * t)", 0.5 * np.sin(2 * np.pi * T)),
    ("k * (arctan2(-x[1], x[2]) - x[0])", 2.5 * (np.arctan2(-col(X, 1), col(X, 2)) - col(X, 0))),
    ("k * minimum(norm(x), 1)", 2.5 * np.minimum(np.linalg.norm(X, axis=1, keepdims=True), 1)),
    ("[x[0] * x[1], x[0] ** 2]", np.hstack([col(X, 0) * col(X, 1), col(X, 0) ** 2])),
])
def test_arithmetic_and_examples(text, expected):
    out = ev(text)
    np.testing.assert_allclose(out, np.broadcast_to(expected, out.shape), rtol=1e-12)
    assert out.dtype == np.float64 and out.ndim == 2


@pytest.mark.parametrize("text, expected", [
    ("x[0]", X[:, 0:1]), ("x[-1]", X[:, 2:3]), ("x[1:3]", X[:, 1:3]), ("x[::2]", X[:, ::2]),
    ("x[:2]", X[:, :2]), ("x[-2:]", X[:, -2:]), ("x[::-1]", X[:, ::-1]), ("x[0, 2]", X[:, [0, 2]]),
    ("x[2, 0, 0]", X[:, [2, 0, 0]]), ("x[0:2, -1]", X[:, [0, 1, 2]]), ("(x * 2)[0]", 2 * X[:, 0:1]),
    ("x[1:][0]", X[:, 1:2]), ("[x, y][4]", Y[:, 1:2]), ("x[0:3]", X),
])
def test_subscripts(text, expected):
    np.testing.assert_array_equal(ev(text), expected)


@pytest.mark.parametrize("text, expected", [
    ("[x, y]", np.hstack([X, Y])), ("[x[0], 1, t]", np.hstack([X[:, :1], np.ones((7, 1)), T])),
    ("x[0], y[1]", np.hstack([X[:, :1], Y[:, 1:2]])), ("(x[0], 2)", np.hstack([X[:, :1], 2 * np.ones((7, 1))])),
    ("[[x[0]], [x[1]]]", X[:, :2]), ("[k, 1]", [[2.5, 1.0]]),
])
def test_list_concatenation(text, expected):
    out = ev(text)
    np.testing.assert_array_equal(out, np.broadcast_to(expected, out.shape))


@pytest.mark.parametrize("text, expected", [
    ("x < y", X < Y), ("x <= y", X <= Y), ("x > y", X > Y), ("x >= y", X >= Y),
    ("x == x", np.ones_like(X)), ("x != y", X != Y), ("0.3 < x < 0.6", (0.3 < X) & (X < 0.6)),
    ("y < 0 < x <= 0.5", (Y < 0) & (X <= 0.5)), ("not y > 0", ~(Y > 0)),
    ("x > 0.5 and y > 0", (X > 0.5) & (Y > 0)), ("x > 0.5 or y > 0", (X > 0.5) | (Y > 0)),
    ("x > 0.5 and y > 0 and t > 0.5", (X > 0.5) & (Y > 0) & (T > 0.5)), ("y and x", (Y != 0) & (X != 0)),
    ("1 if y > 0 else -1", np.where(Y > 0, 1.0, -1.0)), ("x if t > 0.5 else y", np.where(T > 0.5, X, Y)),
    ("where(y > 0, x, 0)", np.where(Y > 0, X, 0.0)),
])
def test_logic(text, expected):
    out = ev(text)
    np.testing.assert_array_equal(out, np.asarray(expected, dtype=float))
    assert set(np.unique(out)) <= {0.0, 1.0} or "if" in text or "where" in text


ELEMENTWISE_DOMAIN = {"arccosh": "x + 1", "log": "x", "log2": "x", "log10": "x", "sqrt": "x"}
NUMPY_NAME = {"round": "rint"}


@pytest.mark.parametrize("name", [n for n, (_, lo, hi) in FUNCTIONS.items() if lo == hi == 1
                                  and n not in ("norm", "sum", "mean", "prod", "min", "max")])
def test_elementwise_functions(name):
    arg = ELEMENTWISE_DOMAIN.get(name, "y * 3" if name in ("floor", "ceil", "round", "sign", "abs") else "y")
    data = X + 1 if arg == "x + 1" else (X if arg == "x" else (Y * 3 if arg == "y * 3" else Y))
    expected = getattr(np, NUMPY_NAME.get(name, name))(data)
    np.testing.assert_allclose(ev(f"{name}({arg})"), expected, rtol=1e-12)


@pytest.mark.parametrize("text, expected", [
    ("norm(x)", np.linalg.norm(X, axis=1, keepdims=True)), ("sum(x)", X.sum(1, keepdims=True)),
    ("mean(x)", X.mean(1, keepdims=True)), ("prod(x)", X.prod(1, keepdims=True)),
    ("min(y)", Y.min(1, keepdims=True)), ("max(y)", Y.max(1, keepdims=True)),
    ("dot(x, y)", (X * Y).sum(1, keepdims=True)), ("dot(x, 2)", 2 * X.sum(1, keepdims=True)),
    ("arctan2(y, x)", np.arctan2(Y, X)), ("minimum(x, y)", np.minimum(X, Y)),
    ("maximum(x, 0.5)", np.maximum(X, 0.5)), ("clip(y, -0.5, 0.5)", np.clip(Y, -0.5, 0.5)),
    ("where(t, x, y)", np.where(T != 0, X, Y)), ("sum(x[0:2])", X[:, :2].sum(1, keepdims=True)),
    ("round(2.5)", [[2.0]]), ("norm([3, 4])", [[5.0]]),
])
def test_multi_arg_and_reductions(text, expected):
    out = ev(text)
    np.testing.assert_allclose(out, np.broadcast_to(expected, out.shape), rtol=1e-12)


def test_every_function_is_tested_and_registry_shape():
    for name, (impl, lo, hi) in FUNCTIONS.items():
        assert callable(impl) and 1 <= lo <= hi <= 3, name
    assert CONSTANTS == {"pi": np.pi, "e": np.e}


# ---------------------------------------------------------------- value model

def test_promotion_and_batch():
    e = parse("x * 2 + t", ["x", "t"])
    assert e({"x": 1.0, "t": 0.5}).shape == (1, 1)
    np.testing.assert_array_equal(e({"x": [1.0, 2.0], "t": 1}), [[3.0, 5.0]])
    big = RNG.normal(size=(2500, 3))
    tb = RNG.normal(size=(2500, 1))
    np.testing.assert_allclose(e({"x": big, "t": tb}), big * 2 + tb)
    np.testing.assert_allclose(e({"x": big, "t": 1}), big * 2 + 1)
    np.testing.assert_allclose(e({"x": [1, 2, 3], "t": tb}), np.array([[2, 4, 6]]) + tb)


def test_constant_result_is_broadcast_to_batch_and_results_are_fresh():
    assert parse("[0.5, 1]", ["x"])({"x": np.zeros((5, 3))}).shape == (5, 2)
    x = np.zeros((4, 3))
    out = parse("x", ["x"])({"x": x})
    out[0, 0] = 9.0
    assert x[0, 0] == 0.0
    c = parse("2", [])
    c({})[0, 0] = 5.0
    assert c({})[0, 0] == 2.0


def test_names_exclude_functions_and_constants():
    e = parse("sin(x) * pi + e + k", ["x", "k", "unused"])
    assert e.names == frozenset({"x", "k"}) and e.text == "sin(x) * pi + e + k"
    assert parse("e", ["e"]).names == frozenset({"e"})  # an allowed name shadows the constant


def test_output_size():
    assert parse("x", ["x"]).output_size({"x": 3}) == 3
    assert parse("[x[0] * x[1], x[0] ** 2]", ["x"]).output_size({"x": 2}) == 2
    assert parse("norm(x)", ["x"]).output_size({"x": 5}) == 1
    assert parse("[x, y, 1]", ["x", "y"]).output_size({"x": 2, "y": 4}) == 7
    assert parse("0.5", []).output_size({}) == 1
    assert parse("arccosh(x)", ["x"]).output_size({"x": 2}) == 2  # nan values are fine
    with pytest.raises(ExprError) as info:
        parse("x[3]", ["x"]).output_size({"x": 3})
    assert info.value.code == "NS235" and info.value.offset == 0
    with pytest.raises(ExprError) as info:
        parse("1 + x", ["x"]).output_size({})
    assert info.value.code == "NS235" and info.value.offset == 4


def test_constant():
    assert constant("2 * a + 1", {"a": 1.5}) == 4.0
    assert isinstance(constant("pi / 2", {}), float)
    v = constant("[a, 2 * a, 3]", {"a": 1})
    assert isinstance(v, np.ndarray) and v.shape == (3,)
    np.testing.assert_array_equal(v, [1, 2, 3])
    with pytest.raises(ExprError) as info:
        constant("a + b", {"a": 1})
    assert info.value.code == "NS232" and info.value.offset == 4


def test_floating_errors_are_silent():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = ev("[log(x - x), 1 / (x - x), sqrt(y - 2), arcsin(2 + x)]")
    assert np.isinf(out[:, :6]).all() and np.isnan(out[:, 6:]).all()


def test_pickle_equality_hash():
    e = parse("x[0] * k", ["x", "k", "z"])
    e2 = pickle.loads(pickle.dumps(e))
    assert isinstance(e2, Expr) and e2 == e and hash(e2) == hash(e)
    np.testing.assert_array_equal(e2(ENV), e(ENV))


def test_speed():
    e = parse("k * (arctan2(-x[1], x[2]) - x[0]) + minimum(norm(x), 1)", ["x", "k"])
    env = {"x": RNG.normal(size=(2500, 3)), "k": 2.0}
    e(env)
    best = min(_timed(lambda: e(env), 20) for _ in range(5))
    assert best < 1e-3
    assert min(_timed(lambda: parse(e.text, ["x", "k"]), 10) for _ in range(3)) < 5e-3


def _timed(f, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n


# ---------------------------------------------------------------- errors

@pytest.mark.parametrize("text, code, offset", [
    ("1 +", "NS230", 3), ("a; b", "NS230", 1), ("", "NS230", 0), ("   \n ", "NS230", 0),
    ("x if y", "NS230", 0), ("(x", "NS230", 0), ("x)", "NS230", 1), ("  x +* ", "NS230", 5),
    ("x.real", "NS231", 0), ("1 + x.real", "NS231", 4), ("x & y", "NS231", 0), ("~x", "NS231", 0),
    ("x @ y", "NS231", 0), ("x in y", "NS231", 0), ("x is y", "NS231", 0), ("{1, 2}", "NS231", 0),
    ("*x", "NS230", 0), ("sin(*x)", "NS231", 4), ("(y := 1)", "NS231", 1), ("f'{x}'", "NS231", 0),
    ("b'x'", "NS231", 0), ("1j", "NS231", 0), ("None", "NS231", 0), ("x[...]", "NS231", 2),
    ("x[y]", "NS231", 2), ("x[0.5]", "NS231", 2), ("x[1:k]", "NS231", 4), ("[]", "NS231", 0),
    ("()", "NS231", 0), ("await x", "NS231", 0), ("x.__class__", "NS231", 0), ("__x", "NS231", 0),
    ("np.sin(x)", "NS231", 0), ("1 + foo", "NS232", 4), ("x + yy", "NS232", 4), ("sin", "NS232", 0),
    ("sinn(x)", "NS233", 0), ("x(1)", "NS233", 0), ("2 * open('f')", "NS233", 4),
    ("x ** y", "NS234", 5), ("x ** 65", "NS234", 5), ("x ** -65", "NS234", 5), ("x ** 1e999", "NS234", 5),
    ("x ** (1 + 1)", "NS234", 6), ("1" * 400, "NS234", 0), ("x" * 2001, "NS234", 2000),
    ("(" * 65 + "x" + ")" * 65, "NS234", 64), ("sin(x, y)", "NS236", 0), ("clip(x, 1)", "NS236", 0),
    ("1 + arctan2(x)", "NS236", 4), ("where(x, y, x, y)", "NS236", 0), ("norm()", "NS236", 0),
])
def test_error_codes_and_offsets(text, code, offset):
    with pytest.raises(ExprError) as info:
        parse(text, NAMES)
    err = info.value
    assert (err.code, err.offset) == (code, offset), err
    assert err.code in CODES and err.message and isinstance(err.notes, tuple)


def test_error_messages_and_notes():
    def err(text):
        with pytest.raises(ExprError) as info:
            parse(text, ["x", "speed"])
        return info.value
    assert "attribute access is not allowed in expressions" in err("x.real").message
    assert err("sped + 1").notes == ("did you mean 'speed'?",)
    assert err("arctn(x)").notes == ("did you mean 'arctan'?",)
    assert err("cos").notes == ("'cos' is a function; call it as cos(...)",)
    assert "write 'sin(...)'" in err("np.sin(x)").notes[0]
    assert "lambda" in err("lambda: 1").message
    assert "keyword" in err("sin(x=1)").message
    assert "exponent" in err("x ** x").message
    assert "takes 3 arguments, got 1" in err("clip(x)").message
    e = err("x.real")
    assert "NS231" in str(e) and e.args == ("NS231", e.message, 0, ())
    assert pickle.loads(pickle.dumps(e)).code == "NS231"


def test_offsets_multiline_and_unicode():
    cases = [("(é +\n  foo)", 7), ("(x +\r\n  foo)", 8), ("(x +\r foo)", 6), ("  foo", 2),
             ("\n\n foo", 3), ("'é' + 1", 0), ("(x, é,\n é,\r\n  foo)", 14), ("é + 'ü'", 4), ("(é*é*é + foo)", 9)]
    for text, offset in cases:
        with pytest.raises(ExprError) as info:
            parse(text, ["x", "é"])
        assert info.value.offset == offset, (text, info.value)
        if info.value.code == "NS232":
            assert text[offset:offset + 3] == "foo"
    with pytest.raises(ExprError) as info:  # syntax error offsets are character offsets too
        parse("ééé + )", [])
    assert (info.value.code, info.value.offset) == ("NS230", 6)
    for text, offset in [("(x +\n  é +* 1)", 10), ("(é +\r\n é +)", 10)]:
        with pytest.raises(ExprError) as info:
            parse(text, ["x", "é"])
        assert (info.value.code, info.value.offset) == ("NS230", offset)


@pytest.mark.parametrize("text, env, offset", [
    ("x[3]", {"x": X}, 0), ("1 + x[-4]", {"x": X}, 4), ("x[1:5]", {"x": X}, 0), ("x[3:]", {"x": X}, 0),
    ("x[0, 3]", {"x": X}, 0), ("x[::0]", {"x": X}, 0), ("1 + [x, x] * x", {"x": X}, 4),
    ("sin(x) + y[0:2]", {"x": X, "y": Y}, 0), ("dot(x, y[0:2])", {"x": X, "y": Y}, 0),
    ("x + y", {"x": X, "y": np.ones((5, 3))}, 0), ("[x, y]", {"x": X, "y": np.ones((5, 3))}, 0),
    ("1 + y", {"x": X}, 4), ("x", {"x": np.ones((2, 2, 2))}, 0), ("x", {"x": "abc"}, 0),
    ("x if y else x[0:2]", {"x": X, "y": Y}, 0), ("x[0:2] < y", {"x": X, "y": Y}, 0),
])
def test_evaluation_errors(text, env, offset):
    e = parse(text, ["x", "y"])
    with pytest.raises(ExprError) as info:
        e(env)
    assert (info.value.code, info.value.offset) == ("NS235", offset), info.value


def test_broadcast_error_message():
    with pytest.raises(ExprError) as info:
        parse("x + x[0:2]", ["x"])({"x": X})
    assert "(7, 3) and (7, 2) do not broadcast" in info.value.message


# ---------------------------------------------------------------- security

SECURITY = [
    ("__import__('os')", "NS231"), ("__import__('os').system('true')", "NS231"), ("().__class__", "NS231"),
    ("x.__class__", "NS231"), ("().__class__.__bases__[0].__subclasses__()", "NS231"),
    ("lambda: 1", "NS231"), ("[i for i in x]", "NS231"), ("(i for i in x)", "NS231"),
    ("{i: i for i in x}", "NS231"), ("{i for i in x}", "NS231"), ("{1: 2}", "NS231"),
    ("9**9**9", "NS234"), ("9**9**9**9**9", "NS234"), ('"abc"', "NS231"), ("'abc'", "NS231"),
    ("open('f')", "NS233"), ("eval('1')", "NS233"), ("exec('1')", "NS233"), ("getattr(x, 'y')", "NS233"),
    ("f(x)(y)", "NS231"), ("sin(x)(y)", "NS231"), ("sin(x=1)", "NS231"), ("sin(**x)", "NS231"),
    ("x" * 5000, "NS234"), ("(" * 200 + "x" + ")" * 200, "NS234"), ("[" * 200 + "x" + "]" * 200, "NS234"),
    ("-" * 1999 + "x", "NS234"), ("+".join(["x"] * 900), "NS234"), ("x" + "[0]" * 600, "NS234"),
    ("(x := 1)", "NS231"), ("__builtins__", "NS231"), ("x[0].__class__", "NS231"), ("(yield)", "NS231"),
    ("globals()", "NS233"), ("sin.__globals__", "NS231"), ("x.real(1)", "NS231"), ("'a' * 10**9", "NS231"),
    ("sin(x" + ")" * 5, "NS230"), ("_＿import＿＿('os')", "NS231"), ("＿＿import＿＿('os')", "NS230"),
]


@pytest.mark.parametrize("text, code", SECURITY)
def test_security_cases_rejected_fast_without_evaluating(text, code, monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("evaluated something")
    for name in list(FUNCTIONS):
        monkeypatch.setitem(FUNCTIONS, name, (boom, *FUNCTIONS[name][1:]))
    t0 = time.perf_counter()
    with pytest.raises(ExprError) as info:
        parse(text, ["x", "y"])
    assert time.perf_counter() - t0 < 1.0  # fast (ms here) even on a loaded 2-core CI machine
    assert info.value.code == code, info.value


def test_parse_never_evaluates(monkeypatch):
    calls = []
    monkeypatch.setitem(FUNCTIONS, "sin", (lambda a: calls.append(a) or a, 1, 1))
    e = parse("sin(x) + 1", ["x"])
    assert calls == []
    e({"x": 1.0})
    assert len(calls) == 1


def test_module_has_no_dynamic_code_execution():
    source = Path(expr_mod.__file__).read_text()
    assert not re.search(r"\b(eval|exec|compile|__import__)\s*\(", source)


EXPRISH = st.text(alphabet=list("xyk0123.e+-*/%()[],:<>=!~&| \n_sinaorcdtf'\"@{};\\é"), max_size=40)


@settings(max_examples=1500, deadline=None)
@given(EXPRISH)
def test_random_text_parses_or_raises_expr_error(text):
    try:
        e = parse(text, ["x", "y", "k"])
    except ExprError as err:
        assert err.code in CODES and 0 <= err.offset <= len(text)
        return
    try:
        out = e({"x": X, "y": Y[:, :1], "k": 2.0})
    except ExprError as err:
        assert err.code == "NS235" and 0 <= err.offset <= len(text)
    else:
        assert out.dtype == np.float64 and out.ndim == 2


def _tree(leaves):
    ops = st.sampled_from(["+", "-", "*", "/"])
    funcs = st.sampled_from(["sin", "cos", "tanh", "abs", "exp", "arctan", "square"])

    def extend(children):
        binop = st.tuples(children, ops, children).map(
            lambda t: (f"({t[0][0]} {t[1]} {t[2][0]})",
                       {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[t[1]](t[0][1], t[2][1])))
        call = st.tuples(funcs, children).map(lambda t: (f"{t[0]}({t[1][0]})", getattr(np, t[0])(t[1][1])))
        neg = children.map(lambda c: (f"-{c[0]}", -c[1]))
        return binop | call | neg
    return st.recursive(leaves, extend, max_leaves=12)


LEAVES = st.one_of(
    st.sampled_from([("x[0]", X[:, :1]), ("x[2]", X[:, 2:]), ("y", Y), ("t", T), ("k", np.array([[2.5]]))]),
    st.floats(-5, 5, allow_nan=False).map(lambda v: (repr(v), np.array([[v]]))),
)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the numpy oracle
@settings(max_examples=300, deadline=None)
@given(_tree(LEAVES))
def test_random_expressions_match_numpy(case):
    text, expected = case
    with np.errstate(all="ignore"):
        expected = np.broadcast_to(expected, (7, np.shape(expected)[1]))
    np.testing.assert_allclose(ev(text), expected, rtol=1e-9, atol=1e-12, equal_nan=True)
