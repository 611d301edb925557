"""
The Monte Carlo robustness campaign: random rigs (:mod:`.rigs`), each run
through the profiles with each controller on the in-process loop.

Layout of the campaign folder::

    campaign.json                     seed, rigs, profiles, controllers, distributions
    rigs/rig_0007.yaml                the plant bench of rig 7
    runs/nominal_<profile>_<ctrl>.json  the nominal bench's run (the 2x reference)
    runs/rig_0007_<profile>_<ctrl>.json one result per run: RMSE per line (uL/s) or error
    report.md, summary.json, montecarlo.png

Every run is written once, atomically; a run whose file exists is not run
again, so an interrupted campaign resumes where it stopped (with the same
seed, profiles and controllers: :func:`prepare` refuses another).  Rig ``i``
and its plant noise depend only on (seed, i): the same seed gives the same
results with any number of workers.  The runs are analysed in memory
(:class:`~microflu_experiments.inprocess_memory.MemoryBag`: no bag file
written and read back); ``keep_bags`` writes the bags instead.  Workers: a
process pool (all cores by default), one rig per task.  No rclpy.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from . import rigs
from .runs import run_loop

PROFILES = ("different_steps", "equal_steps", "triangle")
CONTROLLERS = ("mpc", "pi")
FAIL_FACTOR = 2.0


@dataclass(frozen=True)
class Campaign:
    """What a campaign is; ``out_dir/campaign.json`` holds it."""

    out_dir: Path
    config_dir: Path
    seed: int = 0
    n_rigs: int = 200
    profiles: tuple = PROFILES
    controllers: tuple = CONTROLLERS
    keep_bags: bool = False
    duration_s: float | None = None     # cut every profile (tests)
    #: ``{node: {param: value}}`` for every run (``--set``), e.g. a filter setting
    overrides: tuple = ()

    def sets(self) -> dict:
        out: dict = {}
        for node, param, value in self.overrides:
            out.setdefault(node, {})[param] = value
        return out

    def identity(self) -> dict:
        return {"seed": self.seed, "profiles": list(self.profiles),
                "controllers": list(self.controllers), "duration_s": self.duration_s,
                "overrides": [list(o) for o in self.overrides],
                "config_dir": str(Path(self.config_dir).resolve()),
                "distributions": list(rigs.DISTRIBUTIONS)}

    def run_file(self, rig: int | None, profile: str, controller: str) -> Path:
        name = "nominal" if rig is None else f"rig_{rig:04d}"
        return self.out_dir / "runs" / f"{name}_{profile}_{controller}.json"

    def rig_file(self, rig: int) -> Path:
        return self.out_dir / "rigs" / f"rig_{rig:04d}.yaml"


def prepare(c: Campaign) -> None:
    """
    Create the folder or check that it holds the same campaign.

    Raises
    ------
    ValueError
        The folder holds a campaign with another seed, profiles, controllers
        or config (resuming it with these would mix two campaigns).

    """
    (c.out_dir / "runs").mkdir(parents=True, exist_ok=True)
    (c.out_dir / "rigs").mkdir(exist_ok=True)
    meta = c.out_dir / "campaign.json"
    ident = c.identity()
    if meta.is_file():
        old = json.loads(meta.read_text())
        diff = [k for k in ident if old.get(k) != ident[k]]
        if diff:
            raise ValueError(f"{c.out_dir} holds a campaign with other {diff} "
                             f"({[old.get(k) for k in diff]}); use another folder")
    meta.write_text(json.dumps({**ident, "n_rigs": max(c.n_rigs, _old_rigs(meta))}, indent=2))


def _old_rigs(meta: Path) -> int:
    try:
        return int(json.loads(meta.read_text()).get("n_rigs", 0))
    except (OSError, ValueError):
        return 0


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def run_one(c: Campaign, rig: int | None, profile: str, controller: str,
            plant_bench: Path, overrides: dict) -> dict:
    """One run, its result written to :meth:`Campaign.run_file`."""
    out = c.run_file(rig, profile, controller)
    bag = c.out_dir / "bags" / out.stem / "bag"
    if bag.parent.exists():
        shutil.rmtree(bag.parent)
    if c.keep_bags:
        bag.parent.mkdir(parents=True)
    result = {"rig": rig, "profile": profile, "controller": controller, "ok": False}
    t0 = time.monotonic()
    try:
        cfg = Path(c.config_dir)
        res = run_loop(bag, controller=controller, config_dir=cfg,
                       profile_file=cfg / "profiles.yaml", profile_name=profile,
                       plant_bench=plant_bench, seed=overrides["plant"]["seed"],
                       overrides=overrides, duration_s=c.duration_s,
                       in_memory=not c.keep_bags, time_steps=False)
        result.update(ok=True, rmse_ul_s=res.rmse_ul_s)
    except (ValueError, RuntimeError, OSError) as exc:
        result["error"] = str(exc)
    result["wall_s"] = time.monotonic() - t0
    _write_json(out, result)
    return result


def run_rig(c: Campaign, rig: int | None) -> tuple[int | None, int]:
    """Every missing run of ``rig`` (None: the nominal bench); (rig, runs done)."""
    nominal = Path(c.config_dir) / "bench.yaml"
    todo = [(p, k) for p in c.profiles for k in c.controllers
            if not c.run_file(rig, p, k).is_file()]
    if not todo:
        return rig, 0
    sets = c.sets()
    if rig is None:
        bench, plant = nominal, {"seed": int(c.seed)}
    else:
        base = yaml.safe_load(nominal.read_text())
        rig_dict, summary = rigs.draw_rig(base, c.seed, rig)
        bench = c.rig_file(rig)
        rigs.write_rig(rig_dict, bench)
        plant = {"seed": summary["plant_seed"], "noise_std_m3_s": summary["flow_noise_std_m3_s"]}
    overrides = {**sets, "plant": {**sets.get("plant", {}), **plant}}
    for profile, controller in todo:
        run_one(c, rig, profile, controller, bench, overrides)
    return rig, len(todo)


def _task(args):
    return run_rig(*args)


def run_campaign(c: Campaign, workers: int | None = None, log=print) -> float:
    """Run every missing run (nominal first); the wall seconds it took."""
    prepare(c)
    t0 = time.monotonic()
    run_rig(c, None)
    tasks = [(c, i) for i in range(c.n_rigs)
             if any(not c.run_file(i, p, k).is_file() for p in c.profiles
                    for k in c.controllers)]
    done_before = c.n_rigs - len(tasks)
    workers = max(1, min(workers or os.cpu_count() or 1, max(len(tasks), 1)))
    log(f"montecarlo: {c.n_rigs} rigs x {len(c.profiles)} profiles x {len(c.controllers)} "
        f"controllers, seed {c.seed}: {done_before} rigs already done, {len(tasks)} to run "
        f"on {workers} workers -> {c.out_dir}")
    if tasks:
        _pool_run(tasks, workers, lambda k, rig, n: log(
            f"[{done_before + k}/{c.n_rigs}] rig {rig}: {n} runs; "
            f"{time.monotonic() - t0:.0f} s elapsed, ETA "
            f"{(time.monotonic() - t0) / k * (len(tasks) - k):.0f} s"))
    return time.monotonic() - t0


def _interrupted(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _worker_init() -> None:
    """Workers end quietly on the pool's SIGTERM (the parent handles the interrupt)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _pool_run(tasks, workers: int, progress) -> None:
    """
    The tasks on a process pool; SIGTERM (like Ctrl-C) stops the workers
    too, and the runs written so far stay for the resume.
    """
    ctx = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
    previous = signal.signal(signal.SIGTERM, _interrupted)
    try:
        with ctx.Pool(workers, initializer=_worker_init) as pool:
            for k, (rig, n) in enumerate(pool.imap_unordered(_task, tasks), 1):
                progress(k, rig, n)
    finally:
        signal.signal(signal.SIGTERM, previous)


def load_results(c: Campaign) -> tuple[dict, dict]:
    """
    ``(nominal, runs)``: ``nominal[(profile, ctrl)]`` and
    ``runs[(rig, profile, ctrl)]``, the stored results.
    """
    nominal, runs = {}, {}
    for p in c.profiles:
        for k in c.controllers:
            f = c.run_file(None, p, k)
            if f.is_file():
                nominal[(p, k)] = json.loads(f.read_text())
            for i in range(c.n_rigs):
                f = c.run_file(i, p, k)
                if f.is_file():
                    runs[(i, p, k)] = json.loads(f.read_text())
    return nominal, runs


def failed(run: dict, nominal: dict) -> bool:
    """A run fails if it stopped, or a line's RMSE exceeds FAIL_FACTOR x nominal."""
    if not run.get("ok") or not nominal.get("ok"):
        return True
    return any(not math.isfinite(v) or v > FAIL_FACTOR * nominal["rmse_ul_s"][n]
               for n, v in run["rmse_ul_s"].items())
