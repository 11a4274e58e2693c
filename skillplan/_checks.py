"""Checks of plain values (names, counts, small matrices given as numbers).

Nothing here imports torch or NumPy, so settings (task configs, the planner's,
a dataset's size) are checked before the command line loads the heavy libraries:
an argument error answers at once. Tensor checks are :mod:`skillplan._validation`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["check_choice", "check_covariance_rows", "check_nonnegative_int", "check_positive_int"]


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Require ``value`` to be one of ``choices``."""
    if value not in choices:
        raise ValueError(f"unknown {name} {value!r}; expected one of {', '.join(choices)}")
    return value


def check_positive_int(name: str, value: int) -> int:
    """Require a strictly positive integer."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def check_nonnegative_int(name: str, value: int) -> int:
    """Require an integer ``>= 0``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return value


def check_covariance_rows(
    name: str, rows: Sequence[Sequence[float]], size: int
) -> tuple[tuple[float, ...], ...]:
    """Require a symmetric positive-definite ``size x size`` matrix given row by row.

    The rule of :func:`skillplan._validation.check_covariance` for float64 (symmetric
    within ``1e-6`` of the largest entry, a Cholesky factor exists) for a setting
    written as numbers, such as a goal covariance. Returns the rows as floats.
    """
    try:
        matrix = tuple(tuple(float(v) for v in row) for row in rows)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size}x{size} numbers, got {rows!r}") from None
    if len(matrix) != size or any(len(row) != size for row in matrix):
        raise ValueError(f"{name} must be {size}x{size}, got {rows!r}")
    if not all(math.isfinite(v) for row in matrix for v in row):
        raise ValueError(f"{name} contains NaN or inf")
    scale = max(max(abs(v) for row in matrix for v in row), 1e-30)
    if any(abs(matrix[i][j] - matrix[j][i]) > 1e-6 * scale for i in range(size) for j in range(i)):
        raise ValueError(f"{name} is not symmetric")
    factor = [[0.0] * size for _ in range(size)]  # Cholesky-Banachiewicz, row by row
    for i in range(size):
        for j in range(i + 1):
            rest = matrix[i][j] - sum(factor[i][k] * factor[j][k] for k in range(j))
            if i == j:
                if not rest > 0:
                    raise ValueError(f"{name} is not positive definite")
                factor[i][i] = math.sqrt(rest)
            else:
                factor[i][j] = rest / factor[j][j]
    return matrix
