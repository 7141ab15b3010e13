"""Output helpers of the ``rip-dash`` commands: JSON on stdout and number formatting."""

from __future__ import annotations

import json
import math
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass


__all__ = ["fmt_poles", "fmt_value", "fmt_vec", "jsonable", "print_json"]


def jsonable(value: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy array or scalar
        return jsonable(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def fmt_vec(v: Any) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


def fmt_poles(poles: Any) -> str:
    out = []
    for p in poles:
        p = complex(p)
        if abs(p.imag) < 1e-12 * max(1.0, abs(p.real)):
            out.append(f"{p.real:.4f}")
        elif p.imag > 0:
            out.append(f"{p.real:.4f} +/- {p.imag:.4f}j")
    return ", ".join(out)


def fmt_value(x: float, spec: str = ".4g", unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:{spec}}" + (f" {unit}" if unit else "")
