"""
Run the paper's studies (:mod:`.studies`) on the in-process loop, and
check on one case that the node graph gives the same result.

Layout of the output folder::

    config/                    the config folder the runs use: the given one's
                               files, profiles.yaml with the study profiles added
    runs/<study>/<case>/bag    one bag per case (MCAP, the recorder's layout)
    figures/<study>.png
    graph_check/               the node graph's run of the check case
    report.md, claims.json     (:mod:`.report`)
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from microflu_common.topics import PLANT_STATE, PRESSURE_COMMANDS
from microflu_plant.bench import load_bench

from .. import bagdata
from . import claims, figures
from . import studies as st
from .runs import LoopResult, run_loop

#: the case the node graph reruns (``--graph-check``): the paper's horizon
CHECK_CASE = ("horizon", f"N={st.PAPER_N}")


@dataclass
class PaperRun:
    """Everything :func:`run_studies` produced."""

    out_dir: Path
    outcomes: dict = field(default_factory=dict)         # study -> StudyOutcome
    runs: dict = field(default_factory=dict)             # study -> {label: LoopResult}
    cases: dict = field(default_factory=dict)            # study -> {label: Case}
    figures: dict = field(default_factory=dict)          # study -> Path
    errors: list = field(default_factory=list)           # (case key, reason)
    graph_check: str = ""
    graph_check_ok: bool | None = None
    wall_s: float = 0.0

    @property
    def claims(self) -> list:
        return [c for o in self.outcomes.values() for c in o.claims]


def prepare_config(out_dir: Path, config_dir: Path, quick: bool = False) -> Path:
    """
    ``out_dir/config``: the YAML files of ``config_dir`` with the study
    profiles added to ``profiles.yaml``.
    """
    dest = Path(out_dir) / "config"
    dest.mkdir(parents=True, exist_ok=True)
    for f in Path(config_dir).glob("*.yaml"):
        shutil.copy2(f, dest / f.name)
    n_lines = load_bench(dest / "bench.yaml").n_lines
    profiles = yaml.safe_load((dest / "profiles.yaml").read_text()) or {}
    profiles.update(st.study_profiles(n_lines, 3.0 if quick else 8.0))
    (dest / "profiles.yaml").write_text(yaml.safe_dump(profiles, sort_keys=False))
    return dest


def run_case(case: st.Case, cfg: Path, out_dir: Path, seed: int,
             duration_s: float | None = None) -> LoopResult:
    bag = Path(out_dir) / "runs" / case.study / case.label.replace(" ", "_") / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    return run_loop(bag, controller="mpc", config_dir=cfg, profile_file=cfg / "profiles.yaml",
                    profile_name=case.profile, seed=seed, overrides=case.overrides,
                    duration_s=duration_s)


def run_studies(out_dir: Path, config_dir: Path, *, quick: bool = False, seed: int = 0,
                studies=None, log=print) -> PaperRun:
    """
    Every case of ``studies`` (default all), evaluated and drawn.
    ``quick``: the cut-down cases (tests).
    """
    t0 = time.monotonic()
    out = PaperRun(Path(out_dir))
    cfg = prepare_config(out_dir, config_dir, quick)
    n_lines = load_bench(cfg / "bench.yaml").n_lines
    todo = [c for c in st.cases(n_lines, quick) if studies is None or c.study in studies]
    for k, case in enumerate(todo, 1):
        t1 = time.monotonic()
        try:
            res = run_case(case, cfg, out_dir, seed, 6.0 if quick and case.noise else None)
        except (ValueError, RuntimeError, OSError) as exc:
            out.errors.append((case.key, str(exc)))
            log(f"[{k}/{len(todo)}] {case.key}: FAILED: {exc}")
            continue
        out.runs.setdefault(case.study, {})[case.label] = res
        out.cases.setdefault(case.study, {})[case.label] = case
        log(f"[{k}/{len(todo)}] {case.key}: {res.analysis.t_end - res.analysis.t_start:.0f} s "
            f"simulated in {time.monotonic() - t1:.2f} s")
    for study, runs in out.runs.items():
        out.outcomes[study] = claims.EVALUATORS[study](runs)
        out.figures[study] = figures.draw(study, runs, Path(out_dir) / "figures" /
                                          f"{study}.png", n_lines)
    out.wall_s = time.monotonic() - t0
    return out


def preview(run: PaperRun, config_dir: Path, *, quick: bool = False, seed: int = 0,
            log=print) -> None:
    """
    Beyond the paper: Table 1 with the MPC + preview row (:mod:`.preview_study`),
    added to ``run`` as the study ``preview``.
    """
    from . import preview_study
    profiles = ("different_steps", "equal_steps", "triangle")
    runs, outcome = preview_study.run(run.out_dir, config_dir, profiles, seed, log,
                                      duration_s=12.0 if quick else None)
    run.outcomes["preview"] = outcome
    run.runs["preview"] = {label: runs[("different_steps", label)]
                           for label, _, _ in preview_study.ROWS[:2]}
    run.figures["preview"] = figures.pressures_and_flows(
        run.runs["preview"], run.out_dir / "figures" / "preview.png")


# ------------------------------------------------------------------ node graph check
def set_arguments(overrides: dict) -> list[str]:
    """``--set node.param=value`` arguments of ``run_experiments`` for ``overrides``."""
    args = []
    for node, values in overrides.items():
        for key, value in values.items():
            text = ("[" + ", ".join(repr(float(v)) for v in value) + "]"
                    if isinstance(value, (list, tuple)) else repr(value))
            args += ["--set", f"{node}.{key}={text}"]
    return args


def compare_bags(bag_a: Path, bag_b: Path) -> tuple[bool, str]:
    """
    Whether the true flows and the commands of two bags are equal to the
    last bit, and the largest differences.
    """
    a, b = bagdata.load_bag(bag_a), bagdata.load_bag(bag_b)
    parts, same = [], True
    for topic, fld in ((PLANT_STATE, "position"), (PRESSURE_COMMANDS, "effort")):
        sa, sb = a.series(topic), b.series(topic)
        if sa is None or sb is None or sa.names != sb.names:
            return False, f"{topic}: missing or different names"
        va, vb = sa.columns(fld, sa.names), sb.columns(fld, sb.names)
        n = min(len(va), len(vb))
        equal = len(va) == len(vb) and np.array_equal(va, vb) and np.array_equal(sa.t, sb.t)
        same &= equal
        diff = float(np.max(np.abs(va[:n] - vb[:n]))) if n else float("nan")
        parts.append(f"{topic}: {len(va)} / {len(vb)} samples, "
                     f"{'bit-identical' if equal else f'largest difference {diff:.3g}'}")
    return same, "; ".join(parts)


def graph_check(run: PaperRun, config_dir: Path, seed: int = 0, timeout_s: float = 240.0,
                log=print) -> None:
    """
    Rerun :data:`CHECK_CASE` through the node graph (``run_experiments``,
    separate processes over DDS) and compare its bag with the in-process one.
    """
    study, label = CHECK_CASE
    res, case = run.runs.get(study, {}).get(label), run.cases.get(study, {}).get(label)
    if res is None:
        run.graph_check = f"not run: case {study}/{label} has no in-process result"
        return
    results = run.out_dir / "graph_check"
    if results.exists():
        shutil.rmtree(results)
    cfg = run.out_dir / "config"
    cmd = [sys.executable, "-m", "microflu_experiments.run_experiments", "--config-dir",
           str(cfg), "--results", str(results), "--profiles", case.profile,
           "--controllers", "mpc", "--seed", str(seed)] + set_arguments(case.overrides)
    log(f"graph check: {study}/{label} through the node graph ...")
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    bag = results / f"{case.profile}_mpc" / "bag"
    if not bag.is_dir():
        run.graph_check_ok = False
        run.graph_check = (f"the node graph run failed (exit {proc.returncode}): "
                           f"{(proc.stdout + proc.stderr)[-800:]}")
        return
    run.graph_check_ok, text = compare_bags(bag, res.analysis.bag)
    run.graph_check = (f"{study}/{label}: node graph ({time.monotonic() - t0:.0f} s wall, "
                       f"exit {proc.returncode}) against in process: {text}")
