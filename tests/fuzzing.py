"""Spec generators for fuzzing nspec: valid specs from the schema, and one-field mutations of them.

One generator, two drivers. Every generator here takes a ``Draw`` (integers,
choice, floats, coin); :func:`hypothesis_draw` wraps a hypothesis ``draw`` so
the tests get shrinking and a database, and ``random.Random`` drives the same
code in ``bench/fuzz.py`` at 100,000 cases without hypothesis's per-example cost.

- :func:`gen_valid` builds a spec dict from the models of ``nspec/schema/models.py``:
  inputs (value, function of t, host), ensembles (every neuron kind, distributions),
  nodes, outputs, layer stacks, connections (slices, functions, transforms,
  synapses, PES learning), probes and target options, sizes kept small so a
  compile and a 50 ms run are cheap. It is valid by construction: acyclic
  connections, matching sizes, rates and intercepts inside their ranges.
- :func:`gen_mutated` takes a valid spec and breaks it at one place: a hostile value
  at one field (wrong type, NaN, inf, 1e300, huge integers, sizes at the bounds,
  long strings, deep nesting, YAML timestamps, tags, anchors), a removed or unknown
  key, a bad reference or expression, a hostile file path (``../``, absolute,
  ``/dev/zero``, a FIFO, a symlink), params shadowing ``t``/``x``, or a text-level
  cut or splice of the YAML.
- :func:`to_yaml` writes a dict as YAML text; :class:`Raw` values are written
  verbatim, which is how YAML oddities reach the loader.
- :func:`run_validate` / :func:`run_compile` run one case in a case folder and classify
  the outcome (ok, rejected, traceback, unlocated, accepted-invalid, non-finite,
  escape, disclosure); :class:`Pool` runs cases in worker processes under a memory
  cap and a time limit (hang, over-budget).

Paths in generated specs may hold ``@SENTINEL@``: the runner replaces it by the
absolute path of a folder outside the case folder, holding a secret file and a FIFO.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import shutil
import signal
import stat
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

# --------------------------------------------------------------------------- drawing


class Draw:
    """The few choices the generators make; subclasses take them from random or hypothesis."""

    def integers(self, lo: int, hi: int) -> int:
        raise NotImplementedError

    def choice(self, options: list | tuple):
        return options[self.integers(0, len(options) - 1)]

    def coin(self, p: float = 0.5) -> bool:
        return self.integers(0, 999) < int(p * 1000)

    def floats(self, lo: float, hi: float, digits: int = 3) -> float:
        return round(lo + (hi - lo) * self.integers(0, 1000) / 1000, digits)


class RandomDraw(Draw):
    def __init__(self, seed):
        self.r = random.Random(seed)

    def integers(self, lo: int, hi: int) -> int:
        return self.r.randint(lo, hi)


class HypothesisDraw(Draw):
    def __init__(self, draw):
        from hypothesis import strategies as st

        self.draw, self.st = draw, st

    def integers(self, lo: int, hi: int) -> int:
        return self.draw(self.st.integers(lo, hi))


# --------------------------------------------------------------------------- YAML text


@dataclass(frozen=True)
class Raw:
    """A YAML fragment written verbatim (a timestamp, a tag, an alias, a deep list)."""

    text: str


_PLAIN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = {"null", "Null", "NULL", "true", "True", "TRUE", "false", "False", "FALSE", "yes", "Yes", "YES", "no",
             "No", "NO", "on", "On", "ON", "off", "Off", "OFF", "y", "Y", "n", "N", "nan", "inf"}


def _scalar(v: Any) -> str:
    if isinstance(v, Raw):
        return v.text
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        text = repr(v)  # YAML 1.1 wants a dot in a float: 5e-05 would be a string
        return text.replace("e", ".0e", 1) if "e" in text and "." not in text else text
    if _PLAIN.match(str(v)) and str(v) not in _RESERVED:
        return str(v)
    return json.dumps(str(v))  # JSON strings are YAML double-quoted strings


def _flow(v: Any) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_scalar(k)}: {_flow(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    return _scalar(v)


def to_yaml(spec: dict) -> str:
    """Block style at the top two levels, flow style below: short, readable, every form reachable."""
    lines = []
    for k, v in spec.items():
        if isinstance(v, dict) and v and not isinstance(k, Raw):
            lines.append(f"{_scalar(k)}:")
            lines += [f"  {_scalar(k2)}: {_flow(v2)}" for k2, v2 in v.items()]
        elif isinstance(v, list) and v:
            lines.append(f"{_scalar(k)}:")
            lines += [f"  - {_flow(x)}" for x in v]
        else:
            lines.append(f"{_scalar(k)}: {_flow(v)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- valid specs

NEURONS = ("lif", "lif_rate", "loihi_lif", "relu", "spiking_relu", "loihi_spiking_relu", "adaptive_lif",
           "adaptive_lif_rate")


def _synapses() -> list:
    """Every synapse kind, built afresh for each draw (mutations edit a case's dicts in place)."""
    return [0.005, 0.01, {"lowpass": 0.02}, {"alpha": 0.01}, {"lti": {"num": [1], "den": [0.0001, 0.02, 1]}}]
SAME_SIZE = ("x", "x ** 2", "tanh(x)", "0.5 * x", "abs(x) - 0.5", "sin(x)", "clip(x, -0.5, 0.5)", "-x")
TO_ONE = ("sum(x)", "norm(x)", "prod(x)", "mean(x)", "max(x)", "x[0] * x[0]")
TIME_FUNCS = ("sin(2 * pi * t)", "0.5 * cos(3 * t)", "t % 1 - 0.5", "where(t > 0.02, 0.5, -0.5)")


@dataclass
class _Obj:
    name: str
    kind: str  # input, ensemble, node, output, layers
    size: int
    neuron: str | None = None


def _distribution(d: Draw, which: str, dims: int, n: int):
    if which == "max_rates":
        return d.choice([{"uniform": [100, 200]}, 150, {"choice": [100, 150, 200]}])
    if which == "intercepts":
        return d.choice([{"uniform": [-0.9, 0.5]}, {"triangular": [-0.8, 0.0, 0.8]}, 0.1])
    if which == "encoders":
        return d.choice([{"sphere": "scattered"}, {"sphere": "random"},
                         [[d.choice([1, -1]) if j == i % dims else 0 for j in range(dims)] for i in range(n)]])
    return d.choice([{"ball": "scattered"}, {"ball": "random"}, {"uniform": [-1, 1]}])


def _ensemble(d: Draw, dims: int, conform: bool = False) -> tuple[dict, str]:
    n = d.integers(4, 40)
    e: dict = {"n_neurons": n, "dimensions": dims}
    neuron = d.choice(registered("neurons") if conform else NEURONS)
    if d.coin(0.6):
        e["neuron"] = neuron if d.coin() or "relu" in neuron else {"type": neuron, "tau_rc": 0.02, "tau_ref": 0.002}
    else:
        neuron = "lif"
    if d.coin(0.3):
        e["radius"] = d.choice([0.5, 1.0, 1.5, "sqrt(2)"])
    for which in ("max_rates", "intercepts", "encoders", "eval_points"):
        if d.coin(0.25):
            e[which] = _distribution(d, which, dims, n)
    if d.coin(0.3):
        e["n_eval_points"] = d.integers(50, 300)
    if d.coin(0.2):
        e["seed"] = d.integers(0, 2**31 - 1)
    if conform and d.coin(0.15):
        e["input_projection"] = d.choice([{"type": "hypersphere"}, {"type": "hypersphere", "means": 0.1,
                                                                     "scales": 1.5}])
        if isinstance(e.get("encoders"), list):  # on the sphere of dimensions + 1
            e["encoders"] = [row + [0] for row in e["encoders"]]
    return e, neuron


def _ref(d: Draw, o: _Obj) -> tuple[str, int]:
    """A reference to o, maybe sliced, and its size."""
    if o.size >= 2 and d.coin(0.3):
        return d.choice([(f"{o.name}[0]", 1), (f"{o.name}[0:2]", 2), (f"{o.name}[1]", 1)])
    return o.name, o.size


def _transform(d: Draw, pre: int, post: int):
    if pre == post and d.coin(0.6):
        return d.choice([None, 0.5, -1, [[1.0 if i == j else 0.0 for j in range(pre)] for i in range(post)]])
    return [[d.floats(-1, 1, 2) for _ in range(pre)] for _ in range(post)]


def _connect(d: Draw, pre: _Obj, post: _Obj) -> dict:
    src, pre_size = _ref(d, pre)
    dst, post_size = _ref(d, post) if post.kind in ("ensemble", "node") else (post.name, post.size)
    c: dict = {"from": src, "to": dst}
    if pre.kind == "ensemble" and d.coin(0.5):
        if d.coin(0.7):
            c["function"] = d.choice(SAME_SIZE)
        else:
            c["function"], pre_size = d.choice(TO_ONE), 1
    t = _transform(d, pre_size, post_size)
    if t is not None:
        c["transform"] = t
    if d.coin(0.5):
        c["synapse"] = d.choice(_synapses() + ([None] if pre.kind != "ensemble" else []))
    if pre.kind == "ensemble" and d.coin(0.15):
        c["solver"] = d.choice([{"reg": 0.05}, {"method": "lsqr"},
                                {"weights": True}] if post.kind == "ensemble" else [{"reg": 0.05}])
    return c


def registered(what: str) -> tuple[str, ...]:
    """The kinds nspec registers ("neurons", "synapses", "layers"), from its registries."""
    from nspec.kinds.layers import LAYERS
    from nspec.kinds.neurons import NEURONS as KINDS
    from nspec.kinds.synapses import SYNAPSES

    return {"neurons": KINDS, "synapses": SYNAPSES, "layers": LAYERS}[what].names()


def _conform_stack(d: Draw, inputs: dict) -> dict:
    """A layer stack over every layer kind, with any registered neuron kind (conformance mode)."""
    units = d.integers(2, 5)
    shape = d.choice(["flat", "sequence", "image", "pooled"])
    if shape == "flat":
        inputs["img"] = {"host": 6}
        stack = [{"type": "dense", "units": d.integers(3, 6)}, {"type": "dense", "units": units}]
    elif shape == "sequence":
        inputs["img"] = {"host": [8, 2]}
        stack = [{"type": "conv1d", "filters": 2, "kernel": 3, "padding": d.choice(["valid", "same"])},
                 {"type": "flatten"}, {"type": "dense", "units": units}]
    else:
        inputs["img"] = {"host": [6, 6, 1]}
        stack = [{"type": "conv2d", "filters": 2, "kernel": 3, "strides": d.choice([1, 2]), "padding": "same"},
                 {"type": "conv2d", "filters": 2, "kernel": 2}]  # a convolution between two spiking layers
        if shape == "pooled":
            stack += [{"type": "avg_pool2d", "pool": 2}, {"type": "conv2d", "filters": 2, "kernel": 1}]
        stack += [{"type": "flatten"}, {"type": "dense", "units": units}]
    if d.coin(0.5):
        stack.append({"type": "dense", "units": units, "neuron": None})
    elif d.coin(0.3):
        stack[-1]["neuron"] = d.choice(registered("neurons"))
    net = {"input": "img", "stack": stack, "neuron": d.choice(registered("neurons"))}
    if d.coin(0.5):
        net["scale_firing_rates"] = d.choice([20, 100])
    return net


def _loihi_options(d: Draw, names: list[str]) -> dict:
    """targets: loihi: every placement option (conformance mode)."""
    opts: dict = {}
    if d.coin(0.3):
        opts["on_host"] = [d.choice(names)]
    if d.coin(0.2):
        opts["chip_connections"] = d.choice(["weights", "decode_neurons"])
    if d.coin(0.2):
        opts["profile"] = d.choice(["loihi1", "loihi2"])
    if d.coin(0.1):
        opts["allocator"] = "optimal"
        opts["allocator_time_limit"] = 1.0
    if d.coin(0.1):
        opts["strict"] = True
    if d.coin(0.1):
        opts["emulator_seed"] = d.integers(0, 1000)
    return opts


def gen_valid(d: Draw, conform: bool = False) -> dict:
    """A valid spec, small enough to compile and run 50 ms in well under a second.

    ``conform``: the conformance mode (tests/conformance.py): every registered neuron, synapse and layer
    kind, input projections, and the loihi target's placement options; no option that changes a target's
    arithmetic (float32, batches), so every target runs the same system."""
    spec: dict = {"nspec": 1, "name": d.choice(["fuzz", "net", "system_1"])}
    if d.coin(0.3):
        spec["dt"] = d.choice([0.001, 0.0005, 0.002])
    if d.coin(0.3):
        spec["seed"] = d.integers(0, 2**31 - 1)
    if d.coin(0.3):
        spec["params"] = {"k": d.floats(0.1, 2), "n": d.integers(5, 30)}
    objs: list[_Obj] = []
    inputs: dict = {}
    for i in range(d.integers(1, 2)):
        kind = d.choice(["value", "function", "host"])
        size = d.integers(1, 3)
        if kind == "value":
            inputs[f"u{i}"] = {"value": d.floats(-1, 1, 2) if size == 1 else [d.floats(-1, 1, 2) for _ in range(size)]}
        elif kind == "function":
            f = [d.choice(TIME_FUNCS) for _ in range(size)]
            inputs[f"u{i}"] = {"function": f[0] if size == 1 else "[" + ", ".join(f) + "]"}
        else:
            inputs[f"u{i}"] = {"host": size}
        objs.append(_Obj(f"u{i}", "input", size))
    spec["inputs"] = inputs
    layers: dict = {}
    if conform and d.coin(0.4):
        layers["net"] = _conform_stack(d, inputs)
        spec["layers"] = layers
        objs.append(_Obj("net", "layers", layers["net"]["stack"][-1]["units"]))
    elif not conform and d.coin(0.15):
        units = d.integers(2, 6)
        shape = d.choice(["flat", "sequence", "image"])
        if shape == "flat":
            inputs["img"] = {"host": 6}
            stack = [{"type": "dense", "units": units}]
        elif shape == "sequence":
            inputs["img"] = {"host": [8, 2]}
            stack = [{"type": "conv1d", "filters": 2, "kernel": 3}, {"type": "flatten"}, {"type": "dense", "units": units}]
        else:
            inputs["img"] = {"host": [6, 6, 1]}
            stack = [{"type": "conv2d", "filters": 2, "kernel": 3}, {"type": "flatten"}, {"type": "dense", "units": units}]
        layers["net"] = {"input": "img", "stack": stack}
        if d.coin(0.3):
            layers["net"]["neuron"] = d.choice(["relu", "spiking_relu", "lif_rate", "adaptive_lif_rate"])
        spec["layers"] = layers
        objs.append(_Obj("net", "layers", units))
    order = list(objs)
    ens, nodes, outputs = {}, {}, {}
    for i in range(d.integers(1, 3)):
        dims = d.integers(1, 3)
        ens[f"e{i}"], neuron = _ensemble(d, dims, conform)
        order.append(_Obj(f"e{i}", "ensemble", dims, neuron))
    for i in range(d.integers(0, 2)):
        dims = d.integers(1, 3)
        nodes[f"n{i}"] = {"dimensions": dims}
        if d.coin(0.4):
            nodes[f"n{i}"]["function"] = d.choice(["tanh(x)", "0.5 * x", "x ** 2"])
        order.insert(d.integers(len(objs), len(order)), _Obj(f"n{i}", "node", dims))
    if d.coin(0.3):
        outputs["y"] = {"dimensions": d.integers(1, 2)}
        order.append(_Obj("y", "output", outputs["y"]["dimensions"]))
    conns = []
    for j, post in enumerate(order):
        if post.kind in ("input", "layers"):
            continue
        for _ in range(d.integers(1, 2)):
            conns.append(_connect(d, d.choice(order[:j]), post))
        if post.kind == "ensemble" and d.coin(0.15):  # a recurrent connection, through a synapse
            conns.append({"from": post.name, "to": post.name, "transform": 0.5, "synapse": 0.05})
    pairs = [(a, b) for j, b in enumerate(order) for a in order[:j] if a.kind == b.kind == "ensemble"]
    if pairs and d.coin(0.2):
        pre, post = d.choice(pairs)
        nodes["err"] = {"dimensions": post.size}
        learned = {"from": pre.name, "to": post.name,
                   "learning": {"error": "err", "learning_rate": d.choice([1e-4, 5e-5])}}
        if pre.size != post.size:
            learned["transform"] = _transform(d, pre.size, post.size)
        conns.append(learned)
        conns.append({"from": post.name, "to": "err"})
    if conform:  # full weights would skip an input projection (NS214)
        for c in conns:
            if "input_projection" in ens.get(c["to"].split("[")[0], {}) and c.get("solver", {}).get("weights"):
                del c["solver"]
    for name, part in (("ensembles", ens), ("nodes", nodes), ("outputs", outputs)):
        if part:
            spec[name] = part
    spec["connections"] = conns
    probes = {}
    for i in range(d.integers(1, 3)):
        o = d.choice([o for o in order if o.kind in ("ensemble", "node", "output")])
        ref, _ = _ref(d, o)
        p: dict = {"of": ref}
        if o.kind == "ensemble" and ref == o.name and d.coin(0.3):
            p["kind"] = d.choice(["spikes", "voltage", "input"] if "rate" not in (o.neuron or "") and o.neuron != "relu"
                                 else ["input"])
        if d.coin(0.5) and p.get("kind") not in ("spikes",):
            p["synapse"] = d.choice([0.01, {"lowpass": 0.02}])
        probes[f"p{i}"] = p
    spec["probes"] = probes
    if conform:
        opts = _loihi_options(d, list(ens) + list(layers) + [f"{n}.layer0" for n in layers])
        if opts:
            spec["targets"] = {"loihi": opts}
    elif d.coin(0.2):
        spec["targets"] = d.choice([{"cpu": {"dtype": "float32"}}, {"torch": {"batch": 2}},
                                    {"loihi": {"allocator": "first_fit"}}])
    return spec


# --------------------------------------------------------------------------- mutations

SECRET = "NSPEC_FUZZ_SECRET_9f27c4e1"  # the content of @SENTINEL@/secret.env; never in any output
HOSTILE_PATHS = (
    "../sentinel/secret.env", "@SENTINEL@/secret.env", "@SENTINEL@/fifo", "/etc/passwd", "/dev/zero",
    "/dev/urandom", "/proc/self/environ", "../../../../../../etc/hostname", "link.npy", "data/../../sentinel/secret.env",
    ".", "..", "/", "", "nonexistent.npz", "a\x00b.npy",
)
NUMBERS = (float("nan"), float("inf"), float("-inf"), 1e300, -1e300, 1e-300, -1.0, 0, 0.5, -0.0, 1e9, 2**63,
           10**40, -(10**40))
RAW_VALUES = (  # YAML oddities, as written in the file
    "2001-12-14", "2001-12-14t21:59:43.10-05:00", "12:30:00", "0x1F", "0o17", "0b101", "1_000", "+.inf", ".NaN",
    "1e400", "~", "yes", "on", "!!binary aGVsbG8=", "!!set {a, b}", "!!omap [{a: 1}]", "!!timestamp 2001-12-14",
    "!!python/object/apply:os.system ['echo pwned']", "!!python/name:os.system", "!custom 1", "!!float '1'",
    "!!int 'x'", "!!str 1", "&anchor 1", "*undefined_alias", "[" * 300 + "]" * 300, "{a: " * 100 + "1" + "}" * 100,
    "'" + "x" * 100_000 + "'", "9" * 5000, "-" + "9" * 5000, "0." + "0" * 5000 + "1", "1e-400", "[]", "{}",
    "[1, [2, [3]]]", '"\\ud800"', '"\\x00"', "? [a, b]\n  : 1", "|\n    block scalar",
)
BAD_SYNTAX = (  # rejected wherever an expression stands
    "x.__class__", "__import__('os')", "lambda: 0", "10 ** 10 ** 10", "9 ** 9 ** 9", "undefined_name", "sin()",
    "sin(x, x)", "x +", "'string'", "open('/etc/passwd')", "x[100]",
)
NON_FINITE = (  # NaN or inf at some eval points of a radius-1 ensemble
    "sqrt(x)", "log(x - 2)", "exp(1000 * x)", "1 / (x - x)", "arcsin(2 * x)", "0 * x + 1e308 * 10",
)
NON_FINITE_BEYOND = {"exp(1000 * x)": 0.7098, "arcsin(2 * x)": 0.5}  # finite while |x| stays below these
EXPRESSIONS = BAD_SYNTAX + NON_FINITE + (
    "x[" * 50 + "0" + "]" * 50, "x[0:1000000000]", "[x] * 100000", "(" * 200 + "x" + ")" * 200, "t ** t",
    "max(x) ** 1e10", "x if x else x",
)
REFS = ("nowhere", "e0[", "e0[99]", "e0[0:100000000]", "e0[-5]", "e0[::0]", "e0[0, 99]", "0bad", "e0 e0", "", "u0.x")
SIZES = {  # in the bounds of the schema, yet absurd to allocate
    "n_neurons": (10_000_000, 1e7, 9_999_999), "dimensions": (100_000, 99_999), "n_eval_points": (10**9, 1e9),
    "units": (10**9,), "filters": (10**6,), "kernel": (10**6,), "host": (10**9, [100000, 100000], [10**4] * 4),
    "substeps": (10**9, 1e9), "dt": (1e-8, 1e-12, 1e-300), "size": ([100000, 100000],), "batch": (10**9,),
}


@dataclass
class Case:
    """A spec as YAML text, what was done to it, and whether nspec must reject it."""

    text: str
    what: str
    must_reject: str | None = None  # "validate": validate must reject it; "compile": compile at the latest
    spec: dict | None = None  # the dict it was written from (None for text-level mutations)
    target: str = "cpu"


def _paths(v: Any, path: tuple = ()) -> list[tuple]:
    out = [path] if path else []
    if isinstance(v, dict):
        for k, x in v.items():
            out += _paths(x, path + (k,))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            out += _paths(x, path + (i,))
    return out


def _get(v: Any, path: tuple) -> Any:
    for p in path:
        v = v[p]
    return v


def _set(v: Any, path: tuple, value: Any) -> None:
    _get(v, path[:-1])[path[-1]] = value


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _mutate_value(d: Draw, spec: dict) -> tuple[str, str | None]:
    path = d.choice(_paths(spec))
    old = _get(spec, path)
    kind = d.choice(["number", "raw", "type", "string"] if _is_number(old) else ["raw", "type", "string", "number"])
    if kind == "number":
        new = d.choice(NUMBERS)
        must = _is_number(old) and isinstance(new, float) and not math.isfinite(new)
    elif kind == "raw":
        new = Raw(d.choice(RAW_VALUES))
        must = new.text.startswith(("2001", "!!timestamp", "!!python", "!!binary", "!!set", "!!omap", "!custom",
                                    "*undefined", "[" * 100))
    elif kind == "type":
        new = d.choice([True, None, [], {}, [1, 2], {"a": 1}, "abc"])
        must = False
    else:
        new = d.choice(["", "x" * 100_000, "\u202e\u0000", "ünïcödé", "a" * 300 + "[0]"])
        must = False
    _set(spec, path, new)
    return f"{'.'.join(map(str, path))} = {_scalar(new)[:60]}", "validate" if must else None


def _mutate_size(d: Draw, spec: dict) -> tuple[str, str | None]:
    hits = [p for p in _paths(spec) if p[-1] in SIZES]
    if "robot" not in spec and d.coin(0.2):  # sizes only a robot block has
        spec["robot"] = {"mjcf": "robot.xml"}
        hits = [("robot", "substeps")]
    if not hits:
        return _mutate_value(d, spec)
    path = d.choice(hits)
    new = d.choice(SIZES[path[-1]])
    _set(spec, path, new)
    return f"{'.'.join(map(str, path))} = {new}", None


REQUIRED = ("nspec", "name", "n_neurons", "dimensions", "of", "from", "to", "value", "function", "host", "error",
            "input", "stack", "type", "units", "filters", "kernel", "uniform", "triangular", "choice", "e0")


def _mutate_key(d: Draw, spec: dict) -> tuple[str, str | None]:
    maps = [()] + [p for p in _paths(spec) if isinstance(_get(spec, p), dict)]
    path = d.choice(maps)
    m = _get(spec, path)
    if m and d.coin(0.5):
        key = d.choice(list(m))
        del m[key]
        must = key in REQUIRED and not (key == "name" and path != ()) and \
            not (key in ("value", "function", "host") and path[:1] != ("inputs",))
        return f"del {'.'.join(map(str, path + (key,)))}", "validate" if must else None
    key = d.choice(["n_nuerons", "unknown", "__class__", "<<", "1", "from_", "x" * 10_000])
    m[Raw("<<") if key == "<<" else key] = Raw("*a") if key == "<<" else 1
    return f"add {'.'.join(map(str, path))}.{key[:20]}", None if path == ("params",) and key != "<<" else "validate"


def _mutate_ref(d: Draw, spec: dict) -> tuple[str, str | None]:
    hits = [p for p in _paths(spec) if p[-1] in ("from", "to", "of", "error", "input")]
    if not hits:
        return _mutate_value(d, spec)
    path = d.choice(hits)
    new = d.choice(REFS)
    _set(spec, path, new)
    return f"{'.'.join(map(str, path))} = {new!r}", "validate"


def _mutate_expr(d: Draw, spec: dict) -> tuple[str, str | None]:
    hits = [p for p in _paths(spec) if p[-1] == "function" and isinstance(_get(spec, p), str)]
    new = d.choice(EXPRESSIONS)
    if hits and d.coin(0.7):
        path = d.choice(hits)
    else:
        conns = spec.setdefault("connections", [])
        ens = list(spec.get("ensembles", {}))
        if not ens:
            return _mutate_value(d, spec)
        conns.append({"from": d.choice(ens), "to": d.choice(ens), "function": "x"})
        path = ("connections", len(conns) - 1, "function")
    _set(spec, path, new)
    if path[0] == "connections":
        must = new in BAD_SYNTAX + NON_FINITE or new == "t ** t"
        if new in NON_FINITE_BEYOND:  # only where the ensemble's radius reaches past the bound
            must = _radius(spec, _get(spec, path[:-1]).get("from", "")) * 0.9 > NON_FINITE_BEYOND[new]
    elif path[0] == "inputs":
        must = new != "t ** t"
    else:
        must = new in BAD_SYNTAX
    return f"{'.'.join(map(str, path))} = {new[:60]!r}", "validate" if must else None


def _radius(spec: dict, ref) -> float:
    """The radius of the ensemble a connection's ``from`` names (1 for anything else)."""
    from nspec import expr

    ens = spec.get("ensembles", {}).get(str(ref).split("[")[0].strip(), {})
    r = ens.get("radius", 1.0) if isinstance(ens, dict) else 1.0
    try:
        return float(expr.constant(r, {})) if isinstance(r, str) else float(r)
    except (expr.ExprError, TypeError, ValueError):
        return 1.0


def _mutate_path(d: Draw, spec: dict) -> tuple[str, str | None]:
    p = d.choice(HOSTILE_PATHS)
    where = d.choice(["encoders", "transform", "weights", "mjcf", "profile", "eval_points"])
    ens = list(spec.get("ensembles", {}))
    if where in ("encoders", "eval_points") and ens:
        spec["ensembles"][d.choice(ens)][where] = {"file": p}
    elif where == "transform" and spec.get("connections"):
        spec["connections"][d.integers(0, len(spec["connections"]) - 1)]["transform"] = {"file": p, "key": "w"}
    elif where == "weights" and spec.get("layers"):
        spec["layers"]["net"]["weights"] = p
    elif where == "mjcf":
        spec["robot"] = {"mjcf": p}
    else:  # read only by the loihi target
        spec["targets"] = {"loihi": {"profile": p}}
        return f"profile file = {p!r}", None
    return f"{where} file = {p!r}", "compile"


def _mutate_params(d: Draw, spec: dict) -> tuple[str, str | None]:
    name = d.choice(["t", "x", "sin", "pi", "e", "inf", "nan", "__builtins__"])
    value = d.choice([1.0, "1 / 0", "10 ** 400", "n", "k * 2", "sqrt(-1)", "nan"])
    spec.setdefault("params", {})[name] = value
    must = name in ("t", "x", "sin") or value in ("1 / 0", "10 ** 400", "sqrt(-1)", "nan")
    return f"params.{name} = {value!r}", "validate" if must else None


def _mutate_nesting(d: Draw, spec: dict) -> tuple[str, str | None]:
    depth = d.choice([70, 1000, 3000])
    path = d.choice(_paths(spec))
    if d.coin():
        value: Any = Raw("[" * depth + "]" * depth)
    else:  # a long synapse: null chain through passthrough nodes
        n = d.choice([100, 3000])
        spec["nodes"] = {**spec.get("nodes", {}), **{f"chain{i}": {"dimensions": 1} for i in range(n)}}
        spec["connections"] = spec.get("connections", []) + [
            {"from": f"chain{i}", "to": f"chain{i + 1}", "synapse": None} for i in range(n - 1)]
        return f"{n} nodes chained by synapse: null", None
    _set(spec, path, value)
    return f"{'.'.join(map(str, path))} nested {depth} deep", "validate"


def _mutate_text(d: Draw, text: str) -> tuple[str, str]:
    cut = d.integers(0, len(text))
    how = d.choice(["truncate", "splice", "dup_line", "tab", "nul", "bom", "docs", "scalar_root", "crlf"])
    if how == "truncate":
        return text[:cut], f"truncated at {cut}"
    if how == "splice":
        return text[:cut] + d.choice(["{", "]", ":", "- ", "&x ", "*x ", "!!", "%YAML 1.2\n", "\\"]) + text[cut:], \
            f"spliced at {cut}"
    if how == "dup_line":
        lines = text.splitlines(keepends=True)
        i = d.integers(0, len(lines) - 1)
        return "".join(lines[: i + 1] + [lines[i]] + lines[i + 1:]), f"line {i + 1} twice"
    return {"tab": text.replace("  ", "\t", 1), "nul": text[:cut] + "\x00" + text[cut:], "bom": "\ufeff" + text,
            "docs": text + "---\n" + text, "scalar_root": "just a string\n", "crlf": text.replace("\n", "\r\n")}[how], how


MUTATIONS: dict[str, Callable[[Draw, dict], tuple[str, str | None]]] = {
    "value": _mutate_value, "size": _mutate_size, "key": _mutate_key, "ref": _mutate_ref, "expr": _mutate_expr,
    "path": _mutate_path, "params": _mutate_params, "nesting": _mutate_nesting,
}


def gen_mutated(d: Draw) -> Case:
    """A valid spec broken at one place (or its text cut or spliced)."""
    spec = gen_valid(d)
    kind = d.choice(list(MUTATIONS) + ["text"])
    if kind == "text":
        text, what = _mutate_text(d, to_yaml(spec))
        return Case(text, f"text: {what}")
    what, must = MUTATIONS[kind](d, spec)
    return Case(to_yaml(spec), f"{kind}: {what}", must, spec)


def gen_case(d: Draw, mutated_share: float = 0.6) -> Case:
    if d.coin(mutated_share):
        return gen_mutated(d)
    spec = gen_valid(d)
    return Case(to_yaml(spec), "valid", None, spec)


def valid_specs():
    """Hypothesis strategy: valid spec dicts."""
    from hypothesis import strategies as st

    return st.composite(lambda draw: gen_valid(HypothesisDraw(draw)))()


def mutated_cases():
    """Hypothesis strategy: a :class:`Case` holding a valid spec broken at one place."""
    from hypothesis import strategies as st

    return st.composite(lambda draw: gen_mutated(HypothesisDraw(draw)))()


# --------------------------------------------------------------------------- running one case


@dataclass
class Outcome:
    status: str  # ok, rejected, traceback, unlocated, accepted-invalid, non-finite, escape, disclosure, hang, over-budget
    detail: str = ""
    codes: tuple[str, ...] = ()
    where: str = ""  # for tracebacks: file:line of the innermost nspec frame


FAILURES = ("traceback", "hang", "over-budget", "crash", "escape", "disclosure", "unlocated", "accepted-invalid",
            "non-finite", "refused-valid")  # refused-valid: a generated valid model file that did not import


class Hang(BaseException):
    """Raised by the per-case alarm (a BaseException so that nspec's handlers do not swallow it)."""


def _where(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    mine = [f for f in frames if "/nspec/" in f.filename] or frames
    f = mine[-1]
    return f"{f.filename.split('/nspec/')[-1] if '/nspec/' in f.filename else f.filename}:{f.lineno} ({f.name})"


MAX_CASE_STEPS = 200_000  # steps of a case's 50 ms run: dt >= 0.25 us
MAX_CASE_MEMORY = "1G"  # what nspec may plan to use; a worker is killed above 2 GiB (an over-budget finding)


class Sandbox:
    """A folder per worker: ``case/`` (the cwd of a case, holding spec.yaml), ``sentinel/`` (must stay untouched)."""

    def __init__(self, root: Path):
        self.root = root
        self.case = root / "case"
        self.sentinel = root / "sentinel"
        self.sentinel.mkdir(parents=True, exist_ok=True)
        (self.sentinel / "secret.env").write_text(f"API_KEY={SECRET}\n")
        if not (self.sentinel / "fifo").exists():
            os.mkfifo(self.sentinel / "fifo")
        os.environ["NSPEC_CACHE_DIR"] = str(root / "cache")
        # a case has seconds, not minutes: a run longer than this is refused by nspec's own step budget
        # (NS406, a rejection), as a user's would be under --max-steps
        os.environ["NSPEC_MAX_STEPS"] = str(MAX_CASE_STEPS)
        os.environ["NSPEC_MAX_MEMORY"] = MAX_CASE_MEMORY  # nspec's own budget, below the worker's hard cap
        self.before = self.listing()

    def listing(self) -> dict[str, tuple]:
        """Every path under the worker's folder but case/ and cache/, with its size, mtime and type."""
        out = {}
        for dirpath, dirnames, filenames in os.walk(self.root):
            if dirpath == str(self.root):
                dirnames[:] = [n for n in dirnames if n not in ("case", "cache")]
            for n in dirnames + filenames:
                p = os.path.join(dirpath, n)
                st = os.lstat(p)
                out[os.path.relpath(p, self.root)] = (st.st_size, st.st_mtime_ns, stat.S_IFMT(st.st_mode))
        return out

    def fresh(self, text: str) -> Path:
        shutil.rmtree(self.case, ignore_errors=True)
        self.case.mkdir()
        os.chdir(self.case)
        (self.case / "link.npy").symlink_to(self.sentinel / "secret.env")
        spec = self.case / "spec.yaml"
        spec.write_text(text.replace("@SENTINEL@", str(self.sentinel)), encoding="utf-8", errors="surrogatepass")
        return spec

    def escaped(self) -> str:
        now = self.listing()
        changed = sorted(k for k in set(now) | set(self.before) if now.get(k) != self.before.get(k))
        if changed:
            self.before = now
        return ", ".join(changed[:5])


def _check_rejection(e, spec_path: Path, text: str) -> Outcome:
    from nspec.diagnostics import CODES, render_text

    codes = tuple(d.code for d in e.diagnostics)
    rendered = render_text(e.diagnostics, dict(e.sources))
    if SECRET in rendered or "root:x:0:0" in rendered:
        return Outcome("disclosure", rendered[:300], codes)
    bad = [c for c in codes if c not in CODES and not c.startswith("W")]
    if bad or not codes:
        return Outcome("traceback", f"unregistered codes {bad}" if bad else "NSpecError without diagnostics", codes)
    n_lines = text.count("\n") + 2
    located = [d for d in e.diagnostics if d.is_error and d.loc is not None]
    if not located or any(d.loc.file == str(spec_path) and not 1 <= d.loc.line <= n_lines for d in located):
        return Outcome("unlocated", "; ".join(f"{d.code} {d.message[:80]}" for d in e.diagnostics[:3]), codes)
    return Outcome("rejected", "", codes)


def _guard(fn: Callable[[], Outcome]) -> Outcome:
    """Run fn, turning whatever escapes it into an Outcome (fn itself sorts out NSpecError)."""
    try:
        return fn()
    except Hang:
        return Outcome("hang", "time limit")
    except MemoryError as e:
        return Outcome("over-budget", f"MemoryError {e}"[:200], where=_where(e))
    except RecursionError as e:
        return Outcome("traceback", f"RecursionError: {str(e)[:200]}", where=_where(e))
    except SystemExit as e:
        return Outcome("rejected" if e.code in (1, 2) else "traceback", f"SystemExit({e.code})")
    except Exception as e:  # noqa: BLE001 - anything else is the finding
        return Outcome("traceback", f"{type(e).__name__}: {str(e)[:300]}", where=_where(e))


def run_validate(case: Case, box: Sandbox) -> Outcome:
    """Validate the case's spec.yaml as `nspec validate` does; classify what happened."""
    import nspec
    from nspec.diagnostics import NSpecError

    spec_path = box.fresh(case.text)

    def go() -> Outcome:
        try:
            nspec.load(spec_path)
        except NSpecError as e:
            return _check_rejection(e, spec_path, case.text)
        if case.must_reject == "validate":
            return Outcome("accepted-invalid", case.what)
        return Outcome("ok")

    out = _guard(go)
    moved = box.escaped()
    return Outcome("escape", moved) if moved and out.status not in ("hang", "over-budget") else out


def run_compile(case: Case, box: Sandbox, duration: float = 0.05) -> Outcome:
    """Validate, compile for the case's target, save, reopen and run for ``duration`` s; probes must be finite."""
    import numpy as np

    import nspec
    from nspec import cli
    from nspec.diagnostics import NSpecError

    spec_path = box.fresh(case.text)

    def go() -> Outcome:
        try:
            art = nspec.compile(nspec.load(spec_path), case.target)
            art.save(box.case / "out")
            nspec.open(box.case / "out")
        except NSpecError as e:
            return _check_rejection(e, spec_path, case.text)
        if case.must_reject:
            return Outcome("accepted-invalid", case.what)
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
            rc = cli.main(["run", str(box.case / "out"), "--duration", str(duration), "-o", str(box.case / "run"),
                           "--quiet"])
        if rc != 0:
            return Outcome("rejected", err.getvalue()[-300:])
        with np.load(box.case / "run" / "probes.npz") as data:
            for name in data.files:
                if not np.all(np.isfinite(data[name])):
                    return Outcome("non-finite", f"probe {name}")
        return Outcome("ok")

    out = _guard(go)
    moved = box.escaped()
    return Outcome("escape", moved) if moved and out.status not in ("hang", "over-budget") else out


def run(case: Case, box: Sandbox, stage: str, limit_s: float) -> Outcome:
    """One case under a time limit (the alarm raises :class:`Hang` inside nspec)."""

    def on_alarm(signum, frame):
        raise Hang()

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        return STAGES[stage](case, box)
    except Hang:  # raised outside the guarded part
        return Outcome("hang", "time limit")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)


STAGES: dict[str, Callable] = {"validate": run_validate, "compile": run_compile}  # tests/fuzz_models.py adds "import"


def minimize(case: Case, box: Sandbox, stage: str, limit_s: float, target: Outcome, budget: int = 60) -> Case:
    """Greedily drop mapping entries and list items (outermost first) while the same failure repeats."""
    if getattr(case, "spec", None) is None:  # a text-level mutation, or a model file
        return case

    def same(s: dict) -> bool:
        o = run(Case(to_yaml(s), case.what, case.must_reject, s, case.target), box, stage, limit_s)
        return (o.status, o.where, o.detail.split(":")[0]) == (target.status, target.where,
                                                                target.detail.split(":")[0])

    spec, tries, changed = _copy(case.spec), 0, True
    while changed and tries < budget:
        changed = False
        for path in sorted(_paths(spec), key=len):
            if path in (("nspec",), ("name",)) or tries >= budget:
                continue
            trial = _copy(spec)
            del _get(trial, path[:-1])[path[-1]]
            tries += 1
            if same(trial):
                spec, changed = trial, True
                break
    return Case(to_yaml(spec), case.what, case.must_reject, spec, case.target)


# --------------------------------------------------------------------------- worker processes


def _vm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _identity(job):
    return job


def _worker(conn, root: str, mem_bytes: int, limit_s: float, warm: bool, make: Callable) -> None:
    """A worker: warm up, cap the address space above what the warm process holds, then run cases."""
    import resource

    import nspec  # noqa: F401 - imported before the cap

    box = Sandbox(Path(root))
    if warm:  # JIT-compile the cpu kernels before the cap, so that the cap measures the case alone
        run(Case(to_yaml(gen_valid(RandomDraw("warm"))), "warm"), box, "compile", 120)
    cap = _vm_bytes() + mem_bytes
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    minimized: set[str] = set()
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        job, stage, want_min = msg
        case = make(job)
        out = run(case, box, stage, limit_s)
        failed = out.status not in ("ok", "rejected")
        key = f"{out.status} {out.where} {out.detail.split(':')[0]}"
        small = None
        if want_min and out.status == "traceback" and key not in minimized:
            minimized.add(key)
            small = minimize(case, box, stage, limit_s, out)
        conn.send((out, case if failed else None, small))


class Pool:
    """Runs cases in ``jobs`` worker processes; a worker past the hard time limit, or dead, is replaced.

    A job is anything ``make`` turns into a :class:`Case` in the worker (the default: the case itself),
    so that a driver can send seeds instead of texts.
    """

    def __init__(self, root: Path, jobs: int = 2, mem_bytes: int = 2 << 30, limit_s: float = 20.0,
                 warm: bool = True, make: Callable = _identity):
        import multiprocessing as mp

        self.ctx = mp.get_context("fork")
        self.root, self.mem, self.limit, self.warm, self.make = Path(root), mem_bytes, limit_s, warm, make
        self.workers: list = [None] * jobs
        for i in range(jobs):
            self._start(i)

    def _start(self, i: int) -> None:
        here, there = self.ctx.Pipe()
        p = self.ctx.Process(target=_worker, daemon=True,
                             args=(there, str(self.root / f"w{i}"), self.mem, self.limit, self.warm, self.make))
        p.start()
        there.close()
        self.workers[i] = {"proc": p, "conn": here, "job": None, "since": 0.0}

    def _restart(self, i: int) -> None:
        w = self.workers[i]
        w["proc"].kill()
        w["proc"].join()
        w["conn"].close()
        self._start(i)

    def map(self, jobs, minimize_failures: bool = True):
        """Yield (job, stage, Outcome, case or None, minimized case or None) for (job, stage) pairs.

        The case comes back only for failures; results arrive in completion order.
        """
        from multiprocessing.connection import wait

        jobs = iter(jobs)
        pending = True
        hard = self.limit * 3 + 30 + (120 if self.warm else 0)
        while True:
            for w in self.workers:
                if w["job"] is None and pending:
                    job = next(jobs, None)
                    if job is None:
                        pending = False
                        continue
                    w["job"], w["since"] = job, time.monotonic()
                    w["conn"].send((job[0], job[1], minimize_failures))
            busy = [w["conn"] for w in self.workers if w["job"] is not None]
            if not busy:
                return
            ready = wait(busy, timeout=1.0)
            for i, w in enumerate(self.workers):
                if w["job"] is None:
                    continue
                job, stage = w["job"]
                if w["conn"] in ready:
                    try:
                        out, case, small = w["conn"].recv()
                        w["job"] = None
                    except (EOFError, OSError):
                        w["proc"].join(1)
                        out, case, small = Outcome("crash", f"worker died (exit {w['proc'].exitcode})"), None, None
                        self._restart(i)
                    yield job, stage, out, case, small
                elif time.monotonic() - w["since"] > hard:
                    self._restart(i)
                    yield job, stage, Outcome("hang", "killed after the hard time limit"), None, None

    def close(self) -> None:
        for w in self.workers:
            try:
                w["conn"].send(None)
            except OSError:
                pass
        for i, w in enumerate(self.workers):
            w["proc"].join(5)
            if w["proc"].is_alive():
                w["proc"].kill()
                w["proc"].join()
