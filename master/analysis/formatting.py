"""Number formatting shared by the reports' text (Fig. 7, Table II, Fig. 6) and the
commands' lines: scientific notation and fitted polynomials as the paper writes them, and
counts of things."""

from __future__ import annotations

import math


def sci(value: float, digits: int = 3) -> str:
    """Scientific notation as the paper writes it: 1.49e-5, -2.06e-6, 1.00e+3."""
    if not math.isfinite(value):
        return str(value)
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent):+d}"


def counted(n: int, noun: str) -> str:
    """``1 run``, ``2 runs``: a count and its noun (a regular plural)."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def poly_text(coefficients: tuple[float, ...], var: str = "x") -> str:
    """a2 x^2 + a1 x + a0 in the paper's form: 1.49e-5 x^2 - 1.19e-5 x - 3.00e-2."""
    degree = len(coefficients) - 1
    parts = []
    for i, c in enumerate(coefficients):
        power = degree - i
        term = sci(abs(c)) + ("" if power == 0 else f" {var}" if power == 1 else f" {var}^{power}")
        if i == 0:
            parts.append(("-" if c < 0 else "") + term)
        else:
            parts.append(("- " if c < 0 else "+ ") + term)
    return " ".join(parts)
