"""
Opening and closing one SDK session, with every check on the way
(rclpy-free; talks to the SDK only through :class:`.sdk_adapter.FluigentAdapter`).

Opening: (create the simulated instruments) -> detect -> ``fgt_init`` -> the
configured channels exist -> units mbar and ul/min -> the envelope narrowed to
each channel's ``fgt_get_pressureRange`` -> ``fgt_set_pressureLimit`` -> the
safe pressure on every channel.  Closing: the safe pressure on every channel,
then ``fgt_close``, whatever fails on the way.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .config import DriverConfig
from .safety import EnvelopeLimits
from .sdk_adapter import OK, ChannelInfo, FluigentAdapter, pa_to_mbar

NO_INSTRUMENT = (
    "no Fluigent instrument found: check the USB cable and power, and on Linux the udev rule "
    "(see the README); on a PC without hardware, ask the SDK for simulated instruments with "
    "-p simulated_instruments:=\"['TYPE:SERIAL:VERSION:c1,c2']\"")


class SessionError(ValueError):
    """The SDK session cannot be opened as configured; the message says why."""


class SdkSession:
    """
    One SDK session for the configured lines.

    Parameters
    ----------
    adapter : FluigentAdapter
    config : DriverConfig

    Attributes
    ----------
    is_open : bool
        ``fgt_init`` was called and ``fgt_close`` was not (so closing sets the
        safe pressure first).
    channel_text : str
        Each line's pressure and sensor channel, for the log and diagnostics.
    hardware_id : str
        The serial numbers of the instruments detected at the last open
        (``"1001, 1002"``; ``"none"`` before), the diagnostics' hardware id.

    """

    def __init__(self, adapter: FluigentAdapter, config: DriverConfig):
        self.adapter = adapter
        self.config = config
        self.is_open = False
        self.channel_text = ""
        self.hardware_id = "none"

    # ------------------------------------------------------------ open
    def open(self, requested: EnvelopeLimits) -> EnvelopeLimits:
        """
        Open the session; return the envelope limits it allows.

        Raises
        ------
        SessionError
            Naming the step that failed and what to check; the session may be
            half open (:attr:`is_open`), :meth:`close_safely` cleans up.

        """
        found = self._detect()
        self.hardware_id = ", ".join(str(s) for s in sorted({s for s, _ in found}))
        code = self.adapter.init(list(self.config.instrument_serials) or None)
        self.is_open = True
        if code != OK:
            raise SessionError(f"fgt_init failed: {self.adapter.error_name(code)} "
                               f"(detected: {found})")
        pch, sch = self._check_channels()
        problems = self.adapter.use_edge_units(self.config.pressure_channels,
                                               self.config.sensor_channels)
        if problems:
            raise SessionError("units: " + "; ".join(problems))
        limits = self._limits(requested)
        self._program(limits)
        self.channel_text = ", ".join(
            f"{name}: pressure {pch[pi].describe()} sensor {sch[si].describe()}"
            for name, pi, si in zip(self.config.line_names, self.config.pressure_channels,
                                    self.config.sensor_channels))
        return limits

    def reopen(self, requested: EnvelopeLimits) -> EnvelopeLimits:
        """``fgt_close``, then :meth:`open` (after a lost connection)."""
        self.adapter.close()
        self.is_open = False
        return self.open(requested)

    def _detect(self) -> list[tuple[int, str]]:
        a = self.adapter
        found = a.detect()
        present = {s for s, _ in found}
        created = False
        for sim in self.config.simulated:
            if sim.serial in present:
                continue
            code = a.create_simulated(sim.type_name, sim.serial, sim.version, sim.config)
            if code != OK:
                raise SessionError(f"fgt_create_simulated_instr({sim.type_name}, {sim.serial}, "
                                   f"{sim.version}, {list(sim.config)}) failed: "
                                   f"{a.error_name(code)}")
            created = True
        if created:
            found = a.detect()
        if not found:
            raise SessionError(NO_INSTRUMENT)
        serials = [s for s, _ in found]
        missing = [s for s in self.config.instrument_serials if s not in serials]
        if missing:
            raise SessionError(f"instruments {missing} of 'instrument_serials' not found; "
                               f"detected: {found}")
        return found

    def _check_channels(self) -> tuple[list[ChannelInfo], list[ChannelInfo]]:
        a = self.adapter
        code_p, pch = a.pressure_channels()
        code_s, sch = a.sensor_channels()
        for what, code, chans, wanted in (
                ("pressure", code_p, pch, self.config.pressure_channels),
                ("sensor", code_s, sch, self.config.sensor_channels)):
            if code != OK:
                raise SessionError(f"listing {what} channels failed: {a.error_name(code)}")
            bad = [i for i in wanted if i >= len(chans)]
            if bad:
                raise SessionError(
                    f"{what}_channels {list(wanted)} asks for channel(s) {bad}, but the session "
                    f"has {len(chans)} {what} channel(s): "
                    f"{[c.describe() for c in chans] or 'none'}")
        return pch, sch

    def _limits(self, requested: EnvelopeLimits) -> EnvelopeLimits:
        """``requested`` narrowed to each channel's pressure range."""
        n = self.config.n_lines
        lo = np.full(n, float(requested.pressure_min_pa))
        hi = np.full(n, float(requested.pressure_max_pa))
        for k, idx in enumerate(self.config.pressure_channels):
            code, r_lo, r_hi = self.adapter.pressure_range_pa(idx)
            if code != OK:
                raise SessionError(f"fgt_get_pressureRange({idx}) for "
                                   f"{self.config.line_names[k]}: "
                                   f"{self.adapter.error_name(code)}")
            if math.isfinite(r_lo):
                lo[k] = max(lo[k], r_lo)
            if math.isfinite(r_hi):
                hi[k] = min(hi[k], r_hi)
        try:
            return replace(requested, pressure_min_pa=lo, pressure_max_pa=hi).check(n)
        except ValueError as exc:
            raise SessionError(f"the instruments' pressure ranges and the envelope do not "
                               f"fit: {exc}") from None

    def _program(self, limits: EnvelopeLimits) -> None:
        """The hard limits into the instruments, then the safe pressure."""
        a, cfg = self.adapter, self.config
        lo, hi = limits.pressure_min_pa, limits.pressure_max_pa
        for k, idx in enumerate(cfg.pressure_channels):
            code = a.set_pressure_limit_pa(idx, lo[k], hi[k])
            if code != OK:
                raise SessionError(f"fgt_set_pressureLimit({idx}, {pa_to_mbar(lo[k]):g} mbar, "
                                   f"{pa_to_mbar(hi[k]):g} mbar) for {cfg.line_names[k]}: "
                                   f"{a.error_name(code)}")
        for idx in cfg.pressure_channels:
            code = a.set_pressure_pa(idx, limits.safe_pressure_pa)
            if code != OK:
                raise SessionError(f"setting the safe pressure on channel {idx}: "
                                   f"{a.error_name(code)}")

    # ------------------------------------------------------------ close
    def hold_safe(self) -> None:
        """Best effort: the safe pressure on every channel (the bus may be gone)."""
        for idx in self.config.pressure_channels:
            self.adapter.set_pressure_pa(idx, self.config.safe_pressure_pa)

    def close_safely(self) -> str:
        """
        The safe pressure on every channel (if open), then ``fgt_close``;
        never raises.  Returns what happened, one line for the log.
        """
        results = []
        if self.is_open:
            for idx in self.config.pressure_channels:
                try:
                    code = self.adapter.set_pressure_pa(idx, self.config.safe_pressure_pa)
                    results.append(f"{idx}: {self.adapter.error_name(code)}")
                except Exception as exc:  # noqa: BLE001 - go on to the next channel and close
                    results.append(f"{idx}: {type(exc).__name__}: {exc}")
        try:
            closed = self.adapter.error_name(self.adapter.close())
        except Exception as exc:  # noqa: BLE001
            closed = f"{type(exc).__name__}: {exc}"
        self.is_open = False
        return (f"safe pressure {self.config.safe_pressure_pa:g} Pa set on channels "
                f"{results or 'none (no session)'}; fgt_close: {closed}")
