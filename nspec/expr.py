"""The safe expression language used for function strings in specs.

A spec is data, so its expressions are never executed as Python. The text is
parsed with ``ast.parse(text, mode="eval")`` (which only parses), every node is
checked against a whitelist, and the checked tree is compiled once into a tree
of closures over numpy. Grammar (a subset of Python expression syntax)::

    expr  := expr BINOP expr                 BINOP: + - * / // %
           | expr "**" ["-"] NUMBER          literal exponent, |exponent| <= 64
           | ("-" | "+" | "not") expr
           | expr (CMP expr)+                CMP: < <= > >= == !=  (0.0 / 1.0)
           | expr ("and" | "or") expr        elementwise logic (0.0 / 1.0)
           | expr "if" expr "else" expr      where(cond != 0, a, b)
           | FUNC "(" expr ("," expr)* ")"   see FUNCTIONS; no keyword arguments
           | expr "[" index "]"              acts on the last axis
           | "[" expr ("," expr)* "]" | "(" expr "," ... ")"   concatenation
           | "(" expr ")" | NAME | NUMBER | "pi" | "e" | True | False
    index := INT | [INT] ":" [INT] [":" [INT]] | index ("," index)+
             (INT: an integer literal, optionally negative)

Values are 2-D float64 arrays of shape (B, k): B batch rows, width k. Inputs
are promoted (scalar -> (1, 1), (k,) -> (1, k)); literals are (1, 1); binary
operations broadcast numpy-style (widths equal or 1); reductions (norm, sum,
mean, prod, min, max, dot) act on the last axis and give width 1. A result
with one row is broadcast to the largest batch among the 2-D array inputs.
Allowed names shadow the constants pi and e; function names are separate.

Bounds: at most 2000 characters, 1000 nodes and nesting depth 64. Before an
expression is evaluated, the width of every intermediate result is inferred
from the input widths (:meth:`Expr.cost`, no arrays involved): a result wider
than MAX_WIDTH, or more than MAX_CELLS values per row over all intermediates,
is an NS234 error, so evaluating a checked expression on B rows allocates at
most B * MAX_CELLS floats.
"""

from __future__ import annotations

import ast
import functools
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from nspec.diagnostics import did_you_mean

MAX_CHARS, MAX_NODES, MAX_DEPTH, MAX_EXPONENT = 2000, 1000, 64, 64
MAX_WIDTH, MAX_CELLS = 100_000, 2_000_000  # widest result; values per row over all intermediates
REDUCTIONS = frozenset({"norm", "sum", "mean", "prod", "min", "max", "dot"})
CONSTANTS: dict[str, float] = {"pi": np.pi, "e": np.e}


class ExprError(Exception):
    """A problem with an expression; ``offset`` is a 0-based character offset."""

    def __init__(self, code: str, message: str, offset: int = 0, notes: tuple[str, ...] = ()):
        super().__init__(code, message, offset, tuple(notes))
        self.code, self.message, self.offset, self.notes = code, message, offset, tuple(notes)

    def __str__(self) -> str:
        return f"{self.code} at offset {self.offset}: {self.message}"


def _last(f: Callable) -> Callable:
    return lambda a: f(a, axis=-1, keepdims=True)


def _concat(*vals: np.ndarray) -> np.ndarray:
    rows = max(v.shape[0] for v in vals)
    return np.concatenate([v if v.shape[0] == rows else np.broadcast_to(v, (rows, v.shape[1]))
                           for v in vals], axis=1)


_ELEMENTWISE = ("sin cos tan arcsin arccos arctan sinh cosh tanh arcsinh arccosh arctanh exp expm1 "
                "log log1p log2 log10 sqrt square abs sign floor ceil").split()
# name -> (implementation on (B, k) arrays, min_args, max_args)
FUNCTIONS: dict[str, tuple[Callable[..., np.ndarray], int, int]] = {
    **{n: (getattr(np, n), 1, 1) for n in _ELEMENTWISE},
    "round": (np.rint, 1, 1),
    "arctan2": (np.arctan2, 2, 2), "minimum": (np.minimum, 2, 2), "maximum": (np.maximum, 2, 2),
    "clip": (lambda a, lo, hi: np.minimum(np.maximum(a, lo), hi), 3, 3),
    "where": (lambda c, a, b: np.where(c != 0, a, b), 3, 3),
    "norm": (lambda a: np.sqrt(np.sum(a * a, axis=-1, keepdims=True)), 1, 1),
    "sum": (_last(np.sum), 1, 1), "mean": (_last(np.mean), 1, 1), "prod": (_last(np.prod), 1, 1),
    "min": (_last(np.min), 1, 1), "max": (_last(np.max), 1, 1),
    "dot": (lambda a, b: np.sum(a * b, axis=-1, keepdims=True), 2, 2),
}

_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.true_divide,
           ast.FloorDiv: np.floor_divide, ast.Mod: np.mod}
_CMPOPS = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal,
           ast.Eq: np.equal, ast.NotEq: np.not_equal}
_SYMBOLS = {ast.MatMult: "@", ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<",
            ast.RShift: ">>", ast.Invert: "~", ast.Is: "is", ast.IsNot: "is not", ast.In: "in",
            ast.NotIn: "not in"}
_CONSTRUCTS = {"Attribute": "attribute access", "Lambda": "lambda", "ListComp": "a list comprehension",
               "SetComp": "a set comprehension", "DictComp": "a dict comprehension",
               "GeneratorExp": "a generator expression", "Dict": "a dict literal", "Set": "a set literal",
               "Starred": "a starred expression", "NamedExpr": "assignment (:=)", "JoinedStr": "an f-string",
               "FormattedValue": "an f-string", "Await": "await", "Yield": "yield",
               "YieldFrom": "yield from", "Slice": "a slice outside a subscript"}


def _number(node: ast.AST, types: tuple[type, ...] = (int, float, bool)) -> int | float | None:
    """The value of a numeric literal, optionally with a unary minus, else None."""
    neg = isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub)
    inner = node.operand if neg else node
    if isinstance(inner, ast.Constant) and type(inner.value) in types:
        return -inner.value if neg else inner.value
    return None


def _columns(parts: list, k: int) -> slice | list[int]:
    """Resolve literal index parts (ints or (lo, hi, step)) against width k."""
    ranges = []
    for p in parts:
        if isinstance(p, int):
            if not -k <= p < k:
                raise IndexError(f"index {p} is out of range for width {k}")
            ranges.append(range(p % k, p % k + 1))
            continue
        for b in p[:2]:
            if b is not None and not -k <= b <= k:
                raise IndexError(f"slice bound {b} is out of range for width {k}")
        r = range(k)[slice(*p)]
        if not r:
            raise IndexError(f"slice selects no columns of width {k}")
        ranges.append(r)
    if len(ranges) == 1 and ranges[0].step > 0:
        return slice(ranges[0].start, ranges[0].stop, ranges[0].step)
    return [i for r in ranges for i in r]


def _why(exc: Exception, vals: list[np.ndarray]) -> str:
    if "broadcast" in str(exc):
        return "operand shapes " + " and ".join(str(v.shape) for v in vals) + " do not broadcast"
    return str(exc)


class _Compiler:
    def __init__(self, src: str, lead: int, allowed: frozenset[str]):
        self.src, self.lead, self.allowed = src, lead, allowed
        self.starts = [0] + [m.end() for m in re.finditer(r"\r\n|\r|\n", src)]
        self.lines = [src[a:b] for a, b in zip(self.starts, [*self.starts[1:], len(src)])]
        self.uses: dict[str, int] = {}

    def offset(self, node: ast.AST, end: bool = False) -> int:
        """Character offset into the whole text of a node's start (or end)."""
        line, col = (node.end_lineno, node.end_col_offset) if end else (node.lineno, node.col_offset)
        if line is None or col is None:
            return self.lead
        line = min(line, len(self.starts)) - 1
        head = self.lines[line].encode("utf-8")[:col].decode("utf-8", errors="ignore")
        return self.lead + self.starts[line] + len(head)

    def error(self, code: str, message: str, node: ast.AST, notes: Iterable[str | None] = ()) -> ExprError:
        return ExprError(code, message, self.offset(node), tuple(n for n in notes if n))

    def check_size(self, root: ast.AST) -> None:
        count, stack = 0, [(root, 0, root)]
        while stack:
            node, depth, anchor = stack.pop()
            if hasattr(node, "lineno"):  # operators and contexts are not counted
                count, depth, anchor = count + 1, depth + 1, node
            if count > MAX_NODES:
                raise self.error("NS234", f"expression has more than {MAX_NODES} nodes", anchor)
            if depth > MAX_DEPTH:
                raise self.error("NS234", f"expression is nested deeper than {MAX_DEPTH} levels", anchor)
            stack.extend((c, depth, anchor) for c in ast.iter_child_nodes(node))

    def build(self, node: ast.AST) -> Callable[[dict], np.ndarray]:
        method = getattr(self, "c_" + type(node).__name__, None)
        if method is None:
            raise self.disallowed(node)
        return method(node)

    def disallowed(self, node: ast.AST) -> ExprError:
        what = _CONSTRUCTS.get(type(node).__name__, f"'{type(node).__name__}'")
        note = None
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr in FUNCTIONS:
            note = f"write '{node.attr}(...)' instead of '{node.value.id}.{node.attr}(...)'"
        return self.error("NS231", f"{what} is not allowed in expressions", node, [note])

    def apply(self, node: ast.AST, impl: Callable, args: list[Callable]) -> Callable:
        where = self.offset(node)
        seg = self.src[where - self.lead:self.offset(node, end=True) - self.lead]
        seg = seg if len(seg) <= 40 else seg[:37] + "..."

        def run(env: dict) -> np.ndarray:
            vals = [f(env) for f in args]
            try:
                return impl(*vals)
            except (ValueError, IndexError, TypeError) as exc:
                raise ExprError("NS235", f"cannot evaluate '{seg}': {_why(exc, vals)}", where) from None
        return run

    def c_Constant(self, node: ast.Constant) -> Callable:
        if type(node.value) not in (int, float, bool):
            kind = {str: "a string constant", bytes: "a bytes constant", complex: "a complex number"}
            raise self.error("NS231", f"{kind.get(type(node.value), repr(node.value))} is not allowed "
                             "in expressions", node)
        try:
            arr = np.full((1, 1), float(node.value))
        except OverflowError:
            raise self.error("NS234", "number literal is too large", node) from None
        if not np.isfinite(arr[0, 0]):  # 1e400 parses as inf
            raise self.error("NS234", "number literal is too large: it is not a finite float", node,
                             ["numbers must have magnitude below 1.8e308"])
        arr.flags.writeable = False
        return lambda env: arr

    def c_Name(self, node: ast.Name) -> Callable:
        name = node.id
        if name.startswith("__"):
            raise self.error("NS231", f"dunder name '{name}' is not allowed in expressions", node)
        if name in self.allowed:
            self.uses.setdefault(name, self.offset(node))
            return lambda env: env[name]
        if name in CONSTANTS:
            arr = np.full((1, 1), CONSTANTS[name])
            arr.flags.writeable = False
            return lambda env: arr
        notes = [did_you_mean(name, [*self.allowed, *CONSTANTS]),
                 f"'{name}' is a function; call it as {name}(...)" if name in FUNCTIONS else None]
        raise self.error("NS232", f"unknown name '{name}'", node, notes)

    def c_BinOp(self, node: ast.BinOp) -> Callable:
        left = self.build(node.left)
        if isinstance(node.op, ast.Pow):
            p = _number(node.right)
            if p is None or abs(p) > MAX_EXPONENT:
                raise self.error("NS234", f"the exponent of '**' must be a number literal with absolute "
                                 f"value at most {MAX_EXPONENT}", node.right)
            p = float(p)
            return self.apply(node, lambda a: a ** p, [left])
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise self.error("NS231", f"operator '{_SYMBOLS[type(node.op)]}' is not allowed in expressions",
                             node)
        return self.apply(node, op, [left, self.build(node.right)])

    def c_UnaryOp(self, node: ast.UnaryOp) -> Callable:
        if isinstance(node.op, ast.Invert):
            raise self.error("NS231", "operator '~' is not allowed in expressions", node)
        arg = self.build(node.operand)
        if isinstance(node.op, ast.UAdd):
            return arg
        impl = np.negative if isinstance(node.op, ast.USub) else (lambda a: (a == 0).astype(np.float64))
        return self.apply(node, impl, [arg])

    def c_BoolOp(self, node: ast.BoolOp) -> Callable:
        op = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        impl = lambda *vs: functools.reduce(op, [v != 0 for v in vs]).astype(np.float64)
        return self.apply(node, impl, [self.build(v) for v in node.values])

    def c_Compare(self, node: ast.Compare) -> Callable:
        for op in node.ops:
            if type(op) not in _CMPOPS:
                raise self.error("NS231", f"comparison '{_SYMBOLS[type(op)]}' is not allowed in expressions",
                                 node)
        ops = [_CMPOPS[type(op)] for op in node.ops]

        def impl(*vs: np.ndarray) -> np.ndarray:
            out = ops[0](vs[0], vs[1])
            for op, a, b in zip(ops[1:], vs[1:], vs[2:]):
                out = out & op(a, b)
            return out.astype(np.float64)
        return self.apply(node, impl, [self.build(v) for v in [node.left, *node.comparators]])

    def c_IfExp(self, node: ast.IfExp) -> Callable:
        args = [self.build(n) for n in (node.test, node.body, node.orelse)]
        return self.apply(node, FUNCTIONS["where"][0], args)

    def c_Call(self, node: ast.Call) -> Callable:
        func = node.func
        if isinstance(func, ast.Attribute):
            raise self.disallowed(func)
        if not isinstance(func, ast.Name):
            raise self.error("NS231", "only named functions can be called in expressions", node)
        name = func.id
        if name.startswith("__"):
            raise self.error("NS231", f"dunder name '{name}' is not allowed in expressions", func)
        if name not in FUNCTIONS:
            what = "is a variable, not a function" if name in self.allowed else "is not a known function"
            raise self.error("NS233", f"'{name}' {what}", func, [did_you_mean(name, FUNCTIONS)])
        if node.keywords:
            raise self.error("NS231", "keyword arguments are not allowed in expressions", node.keywords[0])
        impl, lo, hi = FUNCTIONS[name]
        args = [self.build(a) for a in node.args]
        if not lo <= len(args) <= hi:
            want = f"{lo}" if lo == hi else f"{lo} to {hi}"
            raise self.error("NS236", f"{name}() takes {want} argument{'s' * (hi != 1)}, "
                             f"got {len(args)}", node)
        return self.apply(node, impl, args)

    def c_Subscript(self, node: ast.Subscript) -> Callable:
        value = self.build(node.value)
        s = node.slice
        parts = [self.index_part(p) for p in (s.elts if isinstance(s, ast.Tuple) and s.elts else [s])]
        cache: dict[int, Any] = {}

        def pick(a: np.ndarray) -> np.ndarray:
            k = a.shape[1]
            if k not in cache:
                cache[k] = _columns(parts, k)
            return a[:, cache[k]]
        return self.apply(node, pick, [value])

    def index_part(self, node: ast.AST) -> int | tuple:
        if isinstance(node, ast.Slice):
            return tuple(None if b is None else self.index_part(b) for b in (node.lower, node.upper, node.step))
        value = _number(node, (int,))
        if value is None:
            raise self.error("NS231", "indices and slice bounds must be integer literals", node)
        return value

    def c_List(self, node: ast.List | ast.Tuple) -> Callable:
        if not node.elts:
            raise self.error("NS231", "an empty list is not allowed in expressions", node)
        return self.apply(node, _concat, [self.build(e) for e in node.elts])

    c_Tuple = c_List


def _widths(node: ast.AST, sizes: Mapping[str, int], allowed: frozenset[str], out: list[tuple[int, ast.AST]]) -> int:
    """The width of ``node``'s value for inputs of the given widths; appends every node's width to out.

    Mirrors the evaluation rules (broadcasting takes the wider, reductions give 1,
    concatenation adds, an index picks its columns) on a checked tree."""
    def sub(n: ast.AST) -> int:
        return _widths(n, sizes, allowed, out)

    if isinstance(node, ast.Name):
        w = int(sizes.get(node.id, 1)) if node.id in allowed else 1
    elif isinstance(node, ast.BinOp):
        w = max(sub(node.left), 1 if isinstance(node.op, ast.Pow) else sub(node.right))
    elif isinstance(node, ast.UnaryOp):
        w = sub(node.operand)
    elif isinstance(node, (ast.BoolOp, ast.Compare, ast.IfExp, ast.Call)):
        args = {ast.BoolOp: lambda: node.values, ast.Compare: lambda: [node.left, *node.comparators],
                ast.IfExp: lambda: [node.test, node.body, node.orelse], ast.Call: lambda: node.args}[type(node)]()
        ws = [sub(a) for a in args]
        w = 1 if isinstance(node, ast.Call) and node.func.id in REDUCTIONS else max(ws, default=1)
    elif isinstance(node, (ast.List, ast.Tuple)):
        w = sum(sub(e) for e in node.elts)
    elif isinstance(node, ast.Subscript):
        k = sub(node.value)
        s = node.slice
        parts = [_index_part(p) for p in (s.elts if isinstance(s, ast.Tuple) and s.elts else [s])]
        try:
            cols = _columns(parts, k)
            w = len(range(k)[cols]) if isinstance(cols, slice) else len(cols)
        except IndexError:
            w = 1  # evaluation reports it
    else:
        w = 1
    out.append((w, node))
    return w


def _index_part(node: ast.AST) -> int | tuple:
    """A checked index literal: an int, or (lo, hi, step) of a slice."""
    if isinstance(node, ast.Slice):
        return tuple(None if b is None else _index_part(b) for b in (node.lower, node.upper, node.step))
    return _number(node, (int,))


@dataclass(frozen=True)
class Expr:
    """A checked, compiled expression; call it with an env of input values."""

    text: str
    names: frozenset[str]
    _fn: Callable[[dict], np.ndarray] = field(repr=False, compare=False)
    _uses: Mapping[str, int] = field(repr=False, compare=False, default_factory=dict)
    _tree: ast.AST | None = field(repr=False, compare=False, default=None)

    def __call__(self, env: Mapping[str, ArrayLike]) -> np.ndarray:
        vals = {}
        for name in self.names:
            if name not in env:
                raise ExprError("NS235", f"no value given for '{name}'", self._uses.get(name, 0))
            try:
                a = np.asarray(env[name], dtype=np.float64)
            except (ValueError, TypeError):
                raise ExprError("NS235", f"value of '{name}' is not numeric", self._uses.get(name, 0)) from None
            if a.ndim > 2:
                raise ExprError("NS235", f"value of '{name}' has {a.ndim} dimensions; at most 2 are allowed",
                                self._uses.get(name, 0))
            vals[name] = a.reshape(1, -1) if a.ndim < 2 else a
        with np.errstate(all="ignore"):
            out = self._fn(vals)
        rows = max((v.shape[0] for v in [*vals.values(), *env.values()]
                    if isinstance(v, np.ndarray) and v.ndim == 2), default=1)
        if out.shape[0] == 1 and rows > 1:
            return np.broadcast_to(out, (rows, out.shape[1])).copy()
        if not out.flags.writeable or any(np.may_share_memory(out, v) for v in vals.values()):
            out = out.copy()
        return out

    def cost(self, sizes: Mapping[str, int]) -> tuple[int, int]:
        """(width of the result, values per row over all intermediates) for inputs of the given
        widths, inferred without evaluating; raises NS234 past MAX_WIDTH or MAX_CELLS."""
        widths: list[tuple[int, ast.AST]] = []
        width = _widths(self._tree, sizes, self.names, widths) if self._tree is not None else 1
        cells = sum(w for w, _ in widths)
        wide = next((n for w, n in widths if w > MAX_WIDTH), None)
        if wide is not None:
            raise ExprError("NS234", f"a value in the expression is {max(w for w, _ in widths)} wide; the limit "
                            f"is {MAX_WIDTH}", self._offset(wide),
                            ("select fewer elements, or reduce them (sum, norm, ...)",))
        if cells > MAX_CELLS:
            raise ExprError("NS234", f"the expression computes {cells} values per evaluation; the limit is "
                            f"{MAX_CELLS}", 0, ("use fewer operations on wide inputs",))
        return width, cells

    def _offset(self, node: ast.AST) -> int:
        """Approximate offset of a node in the text (exact on a one-line ASCII expression)."""
        lead = len(self.text) - len(self.text.lstrip())
        return lead + node.col_offset if getattr(node, "lineno", 0) == 1 else 0

    def output_size(self, sizes: Mapping[str, int]) -> int:
        """The width of the result for inputs of the given widths (bounded by :meth:`cost` first)."""
        missing = sorted(self.names - set(sizes))
        if missing:
            raise ExprError("NS235", f"no size given for '{missing[0]}'", self._uses.get(missing[0], 0))
        self.cost(sizes)
        return self({n: np.full((1, int(sizes[n])), 0.5) for n in self.names}).shape[1]

    def __reduce__(self):
        return parse, (self.text, self.names)


def parse(text: str, allowed_names: Iterable[str]) -> Expr:
    """Parse, check and compile ``text``; raises :class:`ExprError`."""
    if not isinstance(text, str):
        raise ExprError("NS230", f"expression must be a string, not {type(text).__name__}")
    if len(text) > MAX_CHARS:
        raise ExprError("NS234", f"expression is longer than {MAX_CHARS} characters", MAX_CHARS)
    depth = 0
    for i, ch in enumerate(text):
        depth += (ch in "([{") - (ch in ")]}")
        if depth > MAX_DEPTH:
            raise ExprError("NS234", f"brackets are nested deeper than {MAX_DEPTH} levels", i)
    src = text.lstrip()
    lead = len(text) - len(src)
    if not src.strip():
        raise ExprError("NS230", "empty expression", 0)
    comp = _Compiler(src, lead, frozenset(allowed_names))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        if exc.offset is None or exc.lineno is None:
            raise ExprError("NS230", f"syntax error: {exc.msg}", 0) from None
        if exc.offset == 0:  # CPython reports offset 0 when the text ends too early
            raise ExprError("NS230", "syntax error: unexpected end of expression", len(text.rstrip())) from None
        line = min(max(exc.lineno or 1, 1), len(comp.starts))
        offset = min(lead + comp.starts[line - 1] + exc.offset - 1, len(text))
        raise ExprError("NS230", f"syntax error: {exc.msg}", offset) from None
    except ValueError as exc:  # e.g. null bytes or lone surrogates
        raise ExprError("NS230", f"syntax error: {exc}", 0) from None
    except (RecursionError, MemoryError):
        raise ExprError("NS234", "expression is too complex to parse", 0) from None
    comp.check_size(tree.body)
    fn = comp.build(tree.body)
    return Expr(text, frozenset(comp.uses), fn, dict(comp.uses), tree.body)


def constant(text: str, params: Mapping[str, float]) -> float | np.ndarray:
    """Evaluate a constant expression over ``params``: a float, or a 1-D array if wider than 1."""
    out = parse(text, params)(params)
    if out.shape[0] != 1:
        raise ExprError("NS235", f"expression has {out.shape[0]} rows; a constant must have one", 0)
    return float(out[0, 0]) if out.shape[1] == 1 else out[0].copy()
