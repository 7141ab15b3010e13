"""The answer-expression language of a lab: parsed with :mod:`ast` against a whitelist, never ``eval``.

An expression reads one step's results table (:mod:`rip_dash.lab.results`):

* names of the table and attribute access on them (``lqr.K``, ``metrics.fsf.alpha_settling``);
  a name or attribute starting with ``_`` is refused;
* indexing with integer literals, negative ones included (``lqr.K[1]``, ``plant.open_loop_poles[-1]``);
* ``.real`` and ``.imag`` of a (complex) pole;
* numeric literals, string literals, tuples/lists of expressions;
* arithmetic ``+ - * / **`` and unary ``-``/``+``;
* calls to ``abs, min, max, round, argmin, argmax`` only. ``argmin(a, b, c)`` and
  ``argmax(...)`` give the 0-based index of the smallest/largest argument (the first on a
  tie); given one sequence they index into it.

A choice question's answer is an index into its ``options`` (0-based), e.g.
``argmin(metrics.fsf.alpha_settling, metrics.lqr.alpha_settling, metrics.pid.alpha_settling)``
with ``options = ["FSF", "LQR", "PID"]``; an integer literal ``1`` is a fixed answer.

:func:`compile_expr` parses once into a tree of closures; calling the result with a table
evaluates it. Limits: 500 characters, 200 nodes, nesting depth 30, exponents of magnitude at
most 1000 and results of ``**`` below 1e300 in magnitude.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rip_dash.errors import RipDashError

__all__ = ["FUNCTIONS", "MAX_LENGTH", "Compiled", "EvalError", "ExprError", "compile_expr"]

MAX_LENGTH = 500  # characters
MAX_NODES = 200
MAX_DEPTH = 30
MAX_EXPONENT = 1000.0

Evaluator = Callable[[Mapping[str, Any]], Any]


class ExprError(RipDashError):
    """An expression that the whitelist refuses (at parse time)."""


class EvalError(RipDashError):
    """An expression that parsed but cannot be evaluated on a table (unknown name, bad index...)."""


def _argext(args: tuple[Any, ...], pick: Callable[..., Any]) -> int:
    values = args[0] if len(args) == 1 and isinstance(args[0], list | tuple) else args
    if not values:
        raise EvalError("argmin/argmax of nothing")
    nums = [_real(v, "argmin/argmax") for v in values]
    if any(math.isnan(v) for v in nums):
        raise EvalError("argmin/argmax of a NaN (a metric that is undefined for this run)")
    return nums.index(pick(nums))


def _real(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise EvalError(f"{what} needs real numbers, got {type(v).__name__}")
    return float(v)


def _round(x: Any, n: Any = 0) -> float:
    if not isinstance(n, int) or isinstance(n, bool) or abs(n) > 15:
        raise EvalError("round's digits must be a whole number from -15 to 15")
    return float(round(_real(x, "round"), n))


def _minmax(pick: Callable[..., Any]) -> Callable[..., Any]:
    def f(*args: Any) -> float:
        values = args[0] if len(args) == 1 and isinstance(args[0], list | tuple) else args
        if not values:
            raise EvalError("min/max of nothing")
        return pick(_real(v, "min/max") for v in values)

    return f


#: The functions an expression may call.
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "abs": lambda x: abs(x) if isinstance(x, complex) else abs(_real(x, "abs")),
    "min": _minmax(min),
    "max": _minmax(max),
    "round": _round,
    "argmin": lambda *a: _argext(a, min),
    "argmax": lambda *a: _argext(a, max),
}


def _pow(a: Any, b: Any) -> Any:
    if isinstance(b, int | float) and abs(b) > MAX_EXPONENT:
        raise EvalError(f"exponent {b:g} is too large (at most {MAX_EXPONENT:g} in magnitude)")
    if isinstance(a, int | float) and abs(a) > 1.0 and isinstance(b, int | float) and b > 0:
        if b * math.log10(abs(a)) > 300:
            raise EvalError("the power is too large (above 1e300)")
    try:
        return a**b
    except (OverflowError, ZeroDivisionError) as exc:
        raise EvalError(f"power: {exc}") from None


def _div(a: Any, b: Any) -> Any:
    try:
        return a / b
    except ZeroDivisionError:
        raise EvalError("division by zero") from None


_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: _div,
    ast.Pow: _pow,
}
_NUMBER = (int, float, complex)


def _arith(op: Callable[[Any, Any], Any], a: Any, b: Any) -> Any:
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, _NUMBER):
            raise EvalError(f"arithmetic needs numbers, got {type(v).__name__}")
    return op(a, b)


class Compiled:
    """A parsed expression: call it with a results table to evaluate."""

    __slots__ = ("_fn", "names", "text")

    def __init__(self, text: str, fn: Evaluator, names: frozenset[str]) -> None:
        self.text = text
        self._fn = fn
        self.names = names  #: the top-level names it reads

    def __call__(self, table: Mapping[str, Any]) -> Any:
        try:
            return self._fn(table)
        except EvalError:
            raise
        except (ArithmeticError, TypeError, ValueError) as exc:  # e.g. complex < complex
            raise EvalError(f"{self.text!r}: {exc}") from None

    def __repr__(self) -> str:
        return f"Compiled({self.text!r})"


class _Builder:
    def __init__(self) -> None:
        self.names: set[str] = set()
        self.count = 0

    def build(self, node: ast.AST, depth: int) -> Evaluator:
        self.count += 1
        if self.count > MAX_NODES:
            raise ExprError(f"the expression is too long (more than {MAX_NODES} parts)")
        if depth > MAX_DEPTH:
            raise ExprError(f"the expression is nested too deeply (more than {MAX_DEPTH} levels)")
        method = getattr(self, f"_{type(node).__name__}", None)
        if method is None:
            raise ExprError(f"{_describe(node)} is not allowed in an answer expression")
        return method(node, depth + 1)

    def _Constant(self, node: ast.Constant, depth: int) -> Evaluator:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            raise ExprError(f"the literal {v!r} is not allowed (numbers and strings only)")
        if isinstance(v, int) and abs(v) > 10**18:
            raise ExprError("an integer literal is too large")
        return lambda _t: v

    def _Name(self, node: ast.Name, depth: int) -> Evaluator:
        name = node.id
        if name.startswith("_"):
            raise ExprError(f"the name {name!r} is not allowed (it starts with '_')")
        if name in FUNCTIONS:
            raise ExprError(f"{name!r} is a function: call it, e.g. {name}(a, b)")
        self.names.add(name)

        def get(t: Mapping[str, Any]) -> Any:
            if name not in t:
                raise EvalError(f"unknown name {name!r}; the table has: {', '.join(sorted(t))}")
            return t[name]

        return get

    def _Attribute(self, node: ast.Attribute, depth: int) -> Evaluator:
        attr = node.attr
        if attr.startswith("_"):
            raise ExprError(f"the attribute {attr!r} is not allowed (it starts with '_')")
        base = self.build(node.value, depth)

        def get(t: Mapping[str, Any]) -> Any:
            obj = base(t)
            if isinstance(obj, complex | float | int) and attr in ("real", "imag"):
                return float(getattr(complex(obj), attr))
            if isinstance(obj, Mapping):
                if attr not in obj:
                    raise EvalError(f"no name {attr!r} here; there are: {', '.join(sorted(obj))}")
                return obj[attr]
            raise EvalError(f"a {type(obj).__name__} has no attribute {attr!r}")

        return get

    def _Subscript(self, node: ast.Subscript, depth: int) -> Evaluator:
        idx = node.slice
        sign = 1
        if isinstance(idx, ast.UnaryOp) and isinstance(idx.op, ast.USub):
            sign, idx = -1, idx.operand
        if not (isinstance(idx, ast.Constant) and type(idx.value) is int):
            raise ExprError("an index must be a whole-number literal, e.g. K[1] or poles[-1]")
        i = sign * idx.value
        base = self.build(node.value, depth)

        def get(t: Mapping[str, Any]) -> Any:
            seq = base(t)
            if not isinstance(seq, Sequence) or isinstance(seq, str):
                raise EvalError(f"a {type(seq).__name__} cannot be indexed")
            if not -len(seq) <= i < len(seq):
                raise EvalError(f"index {i} is out of range (the sequence has {len(seq)} entries)")
            return seq[i]

        return get

    def _BinOp(self, node: ast.BinOp, depth: int) -> Evaluator:
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise ExprError(f"the operator {type(node.op).__name__} is not allowed (+ - * / ** only)")
        left, right = self.build(node.left, depth), self.build(node.right, depth)
        return lambda t: _arith(op, left(t), right(t))

    def _UnaryOp(self, node: ast.UnaryOp, depth: int) -> Evaluator:
        if not isinstance(node.op, ast.USub | ast.UAdd):
            raise ExprError(f"the operator {type(node.op).__name__} is not allowed (unary - and + only)")
        operand = self.build(node.operand, depth)
        sign = -1 if isinstance(node.op, ast.USub) else 1
        return lambda t: _arith(lambda a, _b: sign * a, operand(t), 0)

    def _Call(self, node: ast.Call, depth: int) -> Evaluator:
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else _describe(node.func)
            raise ExprError(f"a call to {what} is not allowed; only {', '.join(FUNCTIONS)}")
        if node.keywords:
            raise ExprError("keyword arguments are not allowed")
        fn = FUNCTIONS[node.func.id]
        args = [self.build(a, depth) for a in node.args]
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise ExprError("*arguments are not allowed")
        name = node.func.id

        def call(t: Mapping[str, Any]) -> Any:
            try:
                return fn(*(a(t) for a in args))
            except TypeError as exc:
                raise EvalError(f"{name}(): {exc}") from None

        return call

    def _Tuple(self, node: ast.Tuple | ast.List, depth: int) -> Evaluator:
        items = [self.build(e, depth) for e in node.elts]
        return lambda t: tuple(i(t) for i in items)

    _List = _Tuple


def _describe(node: ast.AST) -> str:
    names = {
        "Lambda": "a lambda",
        "ListComp": "a comprehension",
        "GeneratorExp": "a comprehension",
        "SetComp": "a comprehension",
        "DictComp": "a comprehension",
        "Compare": "a comparison",
        "BoolOp": "and/or",
        "IfExp": "an if-expression",
        "NamedExpr": "an assignment (:=)",
        "Dict": "a dict",
        "Set": "a set",
        "JoinedStr": "an f-string",
        "Slice": "a slice",
        "Await": "await",
        "Starred": "*unpacking",
    }
    return names.get(type(node).__name__, f"the construct {type(node).__name__}")


def compile_expr(text: Any) -> Compiled:
    """Parse an answer expression once against the whitelist.

    Raises
    ------
    ExprError
        Not a string, too long, a syntax error or anything outside the whitelist.
    """
    if not isinstance(text, str):
        raise ExprError(f"an answer expression must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExprError(f"the expression is longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ExprError("the expression is empty")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExprError(f"syntax error in {text!r}: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExprError("the expression is nested too deeply") from None
    builder = _Builder()
    try:
        fn = builder.build(tree.body, 0)
    except RecursionError:
        raise ExprError("the expression is nested too deeply") from None
    return Compiled(text, fn, frozenset(builder.names))
