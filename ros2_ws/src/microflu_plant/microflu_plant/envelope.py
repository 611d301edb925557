"""
The simulated regulators' command envelope (a pure core, no rclpy).

A real pressure regulator (Fluigent MFCS / LineUP, driven by
``fluigent_node``) only produces pressures inside its range: a set point
outside it is applied as the nearest range end.  The simulated bench does the
same with the bench's hard limits (``limits.pressure_min`` ..
``limits.pressure_max`` of the bench file: the regulators are ranged to the
reservoirs' rating, 0-150 kPa on the reference bench, with no margin beyond
it), so a finite but absurd command (1e9 Pa, -1e6 Pa) never reaches the
model.  Non-finite commands are refused earlier (the node keeps the last
command).  Rate is not limited here: the regulators' own dynamics are part of
the model.

Examples
--------
>>> env = CommandEnvelope(0.0, 150_000.0)
>>> env.apply(np.array([1e9, 5000.0, -1e6])).tolist()
[150000.0, 5000.0, 0.0]
>>> env.clamped_commands
1
>>> print(env.last_clamp)
command [1e+09, 5000, -1e+06] Pa clamped to the regulators' range [0, 150000] Pa

"""

from __future__ import annotations

import numpy as np


class CommandEnvelope:
    """
    Clamp commands to the regulators' range and count those clamped.

    Parameters
    ----------
    p_min_pa, p_max_pa : float
        The range (Pa gauge), finite, ``p_min_pa < p_max_pa``.

    Attributes
    ----------
    clamped_commands : int
        Commands with at least one entry outside the range.
    last_clamp : str
        Which command was clamped last ('' if none).
    clamped : bool
        Whether the last :meth:`apply` clamped.

    """

    def __init__(self, p_min_pa: float, p_max_pa: float):
        if not (np.isfinite(p_min_pa) and np.isfinite(p_max_pa) and p_min_pa < p_max_pa):
            raise ValueError(f"the regulators' range needs finite p_min_pa < p_max_pa (Pa), "
                             f"got [{p_min_pa}, {p_max_pa}]")
        self.p_min_pa, self.p_max_pa = float(p_min_pa), float(p_max_pa)
        self.clamped_commands = 0
        self.last_clamp = ""
        self.clamped = False

    def apply(self, u: np.ndarray) -> np.ndarray:
        """``u`` (Pa gauge, finite) clamped to the range; counted if changed."""
        u = np.asarray(u, dtype=float)
        out = np.clip(u, self.p_min_pa, self.p_max_pa)
        self.clamped = not np.array_equal(out, u)
        if self.clamped:
            self.clamped_commands += 1
            self.last_clamp = (f"command [{', '.join(f'{v:g}' for v in u)}] Pa clamped to the "
                               f"regulators' range [{self.p_min_pa:g}, {self.p_max_pa:g}] Pa")
        return out
