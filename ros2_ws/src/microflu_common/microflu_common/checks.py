"""
Input checks shared by the cores: clear errors that say what was wrong and
what is expected.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

#: yaml.safe_load's loader, LibYAML's C one where PyYAML has it (the same
#: documents, several times faster: every node reads its bench file at start)
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_yaml(path: str | Path, kind: str, error: type[ValueError] = ValueError):
    """
    Parse a YAML file; ``error`` says which ``kind`` of file could not be
    read or parsed, and why.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"cannot read {kind} file '{path}': {exc.strerror}") from None
    try:
        return yaml.load(text, Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        raise error(f"{kind} file '{path}' is not valid YAML: {exc}") from None


def yaml_number(value, path: str, what: str = "", error: type[ValueError] = ValueError) -> float:
    """
    A finite number read from a YAML file, or ``error`` naming ``path``.

    A string that looks like a float gets the YAML 1.1 hint: PyYAML reads
    ``2.5e9`` as a string; ``2.5e+9`` is a float.
    """
    unit = f" ({what})" if what else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            hint = (f" (a YAML 1.1 reader takes '{value}' for a string: write floats with a "
                    "dot and a signed exponent, e.g. 2.5e+9)")
        raise error(f"'{path}' must be a number{unit}, got {value!r}{hint}")
    value = float(value)
    if not math.isfinite(value):
        raise error(f"'{path}' must be finite{unit}, got {value}")
    return value


def per_line_array(value, n: int, name: str, *, unit: str, allow_inf: bool = False,
                   positive: bool = False) -> np.ndarray:
    """
    ``value`` as a float array of one entry per line (a scalar is broadcast).

    Raises
    ------
    ValueError
        Wrong shape, NaN, an infinity (unless ``allow_inf``) or, with
        ``positive``, a value <= 0; the message names ``name`` and ``unit``.

    """
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or have one value per line (shape ({n},), "
                         f"{unit}), got shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise ValueError(f"{name} must be {'non-NaN' if allow_inf else 'finite'} ({unit}), "
                         f"got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 ({unit}), got {arr.tolist()}")
    return arr


def all_finite(arr: np.ndarray) -> bool:
    """
    ``np.isfinite(arr).all()``, without the Python layers of ``ndarray.all``
    (about half the time on a small array; a controller checks its inputs
    every step).

    Examples
    --------
    >>> all_finite(np.array([1.0, 2.0])), all_finite(np.array([[1.0, np.inf]]))
    (True, False)

    """
    return bool(_logical_and_reduce(np.isfinite(arr), axis=None))


_logical_and_reduce = np.logical_and.reduce


def finite_vector(value, n: int, name: str, what: str) -> np.ndarray:
    """
    ``value`` as a finite float array of shape ``(n,)``.

    Raises
    ------
    ValueError
        Another shape, or a NaN or infinite entry; the message names ``name``
        and says what it holds (``what``, with its unit).

    Examples
    --------
    >>> finite_vector([1, 2], 2, "u_prev", "last pressure references, Pa").tolist()
    [1.0, 2.0]

    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) ({what}), got {arr.shape}")
    if not all_finite(arr):
        raise ValueError(f"{name} must be finite ({what}), got {arr.tolist()}")
    return arr
