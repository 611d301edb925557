"""The ``regulator_model`` contract: per-line regulator models on the wire.

An online estimator (the adaptive controller) publishes the regulator models
it has identified; the Kalman filter (and anything else that predicts with the
bench's regulators) may adopt them.  The message is a standard
``std_msgs/Float64MultiArray`` with a two-dimensional layout:

* ``layout.dim[0]``: ``label`` = the bench's line names joined by commas
  (``"line_1,line_2,line_3"``), ``size`` = number of lines, ``stride`` =
  ``size * 4``;
* ``layout.dim[1]``: ``label`` = :data:`COEFFICIENT_LABEL`, ``size`` = 4,
  ``stride`` = 4;
* ``data`` row-major, one row per line: ``[gain, c1_s, c2_s2, c3_s3]`` for

  .. math:: g\\,u = P + c_1 \\dot P + c_2 \\ddot P + c_3 \\dddot P

  (``u`` the pressure reference, ``P`` the regulator pressure, both Pa gauge;
  the bench file's form with a DC gain ``g``, 1 in a bench file).  A model of
  order ``n < 3`` has ``NaN`` in the coefficients it does not have.

This module is pure (no rclpy): :func:`encode` gives the layout and the data,
:func:`decode` checks them and gives :class:`RegulatorModel`;
``ros_edge.regulator_model_msg`` / ``regulator_model_from_msg`` build and read
the message.  Every check names what was wrong and what is expected: a
message from the network is untrusted input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

#: ``layout.dim[1].label``: the four columns, with their units
COEFFICIENT_LABEL = "gain,c1_s,c2_s2,c3_s3"
#: highest regulator order the contract carries
MAX_ORDER = 3


@dataclass(frozen=True)
class RegulatorModel:
    """One line's regulator: ``gain * u = P + sum_i coefficients[i] * P^(i+1)``.

    ``coefficients`` has the model's order as its length (1 to 3), seconds to
    the power of the derivative order.
    """

    gain: float
    coefficients: tuple[float, ...]

    @property
    def order(self) -> int:
        return len(self.coefficients)


def is_stable(coefficients: Sequence[float]) -> bool:
    """Routh-Hurwitz for ``1 + c1 s + c2 s^2 + c3 s^3`` (orders 1 to 3).

    >>> is_stable([0.35, 0.035, 0.001]), is_stable([0.1, 0.001, 1.0])
    (True, False)
    """
    c = [float(v) for v in coefficients]
    if not c or any(not math.isfinite(v) or v <= 0.0 for v in c):
        return False
    if len(c) == 3:
        return c[0] * c[1] > c[2]
    return True


def check_model(model: RegulatorModel, where: str = "regulator model") -> None:
    """Raise ``ValueError`` unless ``model`` is a finite, stable, order-1..3 model."""
    if not 1 <= model.order <= MAX_ORDER:
        raise ValueError(f"{where}: order {model.order}; 1 to {MAX_ORDER} coefficients "
                         "(c1 s, c2 s^2, c3 s^3) are expected")
    if not (math.isfinite(model.gain) and model.gain > 0.0):
        raise ValueError(f"{where}: gain {model.gain!r}; a finite positive DC gain is expected")
    if not is_stable(model.coefficients):
        raise ValueError(f"{where}: coefficients {list(model.coefficients)} are not a stable "
                         "regulator (positive, finite, and c1*c2 > c3 for order 3 expected)")


def encode(line_names: Sequence[str], models: Sequence[RegulatorModel]
           ) -> tuple[list[tuple[str, int, int]], list[float]]:
    """``(dims, data)``: ``dims`` = ``[(label, size, stride), ...]`` for ``layout.dim``."""
    names = [str(n) for n in line_names]
    if len(models) != len(names):
        raise ValueError(f"{len(models)} regulator models for {len(names)} lines "
                         f"{names}; one model per line is expected")
    if any("," in n for n in names):
        raise ValueError(f"line names {names} contain a comma; the layout label joins "
                         "them with commas")
    data: list[float] = []
    for name, m in zip(names, models):
        check_model(m, f"regulator model of '{name}'")
        row = [float(m.gain), *map(float, m.coefficients)]
        data += row + [math.nan] * (1 + MAX_ORDER - len(row))
    n = len(names)
    return [(",".join(names), n, n * (MAX_ORDER + 1)),
            (COEFFICIENT_LABEL, MAX_ORDER + 1, MAX_ORDER + 1)], data


def decode(dims: Sequence[tuple[str, int, int]], data: Sequence[float],
           line_names: Sequence[str]) -> list[RegulatorModel]:
    """The models in ``data``, checked against the layout and the bench's lines.

    Raises
    ------
    ValueError
        Wrong layout, other lines, wrong size, a gap in the coefficients, or
        a non-finite, non-positive or unstable model; the message says which.
    """
    names = [str(n) for n in line_names]
    want = ",".join(names)
    if len(dims) != 2:
        raise ValueError(f"regulator_model layout has {len(dims)} dimensions; 2 are "
                         f"expected ('{want}', '{COEFFICIENT_LABEL}')")
    (lines_label, n, _), (coef_label, k, _) = dims
    if lines_label != want:
        raise ValueError(f"regulator_model is for lines '{lines_label}'; this bench has '{want}'")
    if coef_label != COEFFICIENT_LABEL or k != MAX_ORDER + 1:
        raise ValueError(f"regulator_model columns '{coef_label}' (size {k}); "
                         f"'{COEFFICIENT_LABEL}' (size {MAX_ORDER + 1}) is expected")
    if n != len(names) or len(data) != n * k:
        raise ValueError(f"regulator_model has {len(data)} values for {n} lines; "
                         f"{len(names) * k} are expected ({len(names)} lines x {k})")
    models = []
    for i, name in enumerate(names):
        row = [float(v) for v in data[i * k:(i + 1) * k]]
        coefs = row[1:]
        order = sum(1 for v in coefs if not math.isnan(v))
        if any(math.isnan(v) for v in coefs[:order]):
            raise ValueError(f"regulator model of '{name}': coefficients {coefs} have a gap; "
                             "NaN is allowed only after the last coefficient")
        m = RegulatorModel(row[0], tuple(coefs[:order]))
        check_model(m, f"regulator model of '{name}'")
        models.append(m)
    return models
