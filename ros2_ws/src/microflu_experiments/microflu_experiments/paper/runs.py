"""
One closed-loop run of the in-process loop, analysed.

:func:`run_loop` builds :class:`~microflu_experiments.inprocess.Loop` for a
controller, a profile (of any profile file), a plant bench, a seed and
``--set``-style overrides, runs it into a bag, and returns the bag's
:class:`~microflu_experiments.analysis.BagAnalysis` on the plant's true flows
with the CPU time of every controller step.  The studies and the Monte Carlo
campaign are made of such runs; nothing here changes the loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from microflu_common.graph import GRAPH
from microflu_common.topics import PLANT_STATE
from microflu_mpc.profiles import load_profile

from ..analysis import BagAnalysis, analyze_bag
from ..inprocess import Loop
from ..inprocess_memory import MemoryBag
from ..sim_graph import SimRun


@dataclass
class LoopResult:
    """What :func:`run_loop` measured."""

    analysis: BagAnalysis
    #: CPU seconds (this thread's) of every controller step: what the machine's
    #: load does not change much
    step_times_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def rmse_ul_s(self) -> dict[str, float]:
        return self.analysis.rmse_ul_s


def config_params_file(config_dir: Path):
    """Graph entry -> its params file in ``config_dir`` (None if it has none)."""
    def find(entry):
        return None if entry.params_file is None else Path(config_dir) / entry.params_file
    return find


def _timed(controller, times: list[float]):
    """``controller.compute`` that also appends its CPU time to ``times``."""
    compute = controller.compute

    def timed(*args):
        t0 = time.thread_time()
        try:
            return compute(*args)
        finally:
            times.append(time.thread_time() - t0)
    return timed


def run_loop(bag: Path, *, controller: str, config_dir: Path, profile_file: Path,
             profile_name: str, plant_bench: Path | None = None, seed: int = 0,
             overrides: dict | None = None, settling_floor_m3_s: float = 0.0,
             duration_s: float | None = None, in_memory: bool = False,
             time_steps: bool = True) -> LoopResult:
    """
    Run ``profile_name`` with ``controller`` in process into ``bag`` and analyse it.

    ``overrides`` is ``{node: {param: value}}`` as ``--set`` gives; the nominal
    bench is ``config_dir/bench.yaml``, the plant's ``plant_bench`` (default
    the nominal one).  ``in_memory``: keep the recording in memory
    (:class:`~microflu_experiments.inprocess_memory.MemoryBag`, the same
    analysis) instead of writing the bag, for campaigns of many runs;
    ``time_steps``: measure the CPU time of every controller step.

    Raises
    ------
    ValueError
        A parameter refused by its node's table, an unknown profile or controller.
    RuntimeError
        The loop stopped (e.g. the filter's gate went to ERROR).

    """
    t0 = time.monotonic()
    nominal = Path(config_dir) / "bench.yaml"
    duration = load_profile(profile_file, profile_name).duration_s
    if duration_s is not None:
        duration = min(duration, duration_s)
    run = SimRun(Path(bag), duration, seed, nominal, Path(plant_bench or nominal),
                 Path(profile_file), profile_name)
    loop = Loop(GRAPH.sim(controller), run, config_params_file(config_dir), overrides or {})
    if in_memory:
        loop.bag_factory = MemoryBag
    times: list[float] = []
    if time_steps:
        loop.controller.compute = _timed(loop.controller, times)
    loop.execute()
    analysis = analyze_bag(bag, source=PLANT_STATE, limits_node=controller,
                           bench_file=str(nominal), settling_abs_tol_m3_s=settling_floor_m3_s,
                           data=loop.bag.data() if in_memory else None)
    return LoopResult(analysis, times, time.monotonic() - t0)
