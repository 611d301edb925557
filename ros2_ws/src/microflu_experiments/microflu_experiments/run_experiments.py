"""
run_experiments: the paper's experiments through the real node graph.

For each setpoint profile (``config/profiles.yaml``) and each controller of
the graph description (:mod:`microflu_common.graph`: the MPC with the Kalman
filter, the PI on the measured flows) it starts the controller's simulated
graph as separate processes in simulated time -- recorder, the estimator if
the controller needs it, controller, reference player, plant
(:mod:`microflu_experiments.sim_graph`) -- runs the profile, stops everything
cleanly, and keeps one MCAP bag per run under the results folder.  Then it
analyses the bags into the paper's Table 1 (RMSE of every line, MPC against
PI, per profile), settling times and constraint checks, writes a figure per
run and a Markdown report, and exits non-zero if any run failed or any
constraint was violated.

Each node's process is started once for all the runs (a node host,
:mod:`microflu_experiments.host_node`, runs the node afresh for every run
with that run's command line; ``--fresh-processes``: a new process per node
and run); a run waits, by graph events, for the previous run's nodes to leave
the ROS graph and for its own to be up, and the time split (start-up, loop,
stop, analysis) is printed at the end.  ``--in-process`` steps the same cores
in this process instead (:mod:`microflu_experiments.inprocess`: no DDS, the
same bags and flows per seed) for sweeps and Monte Carlo studies.

    run_experiments --config-dir config [--profiles different_steps,triangle]
                    [--controllers mpc,pi] [--set mpc.alpha=1.0e-6 ...]
                    [--plant-bench config/bench_perturbed.yaml] [--duration 5]
                    [--in-process | --fresh-processes]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from microflu_common.graph import GRAPH, Composition, Graph
from microflu_common.topics import FLOW_RATES

from .dds_profile import PROFILE_VARIABLES, discovery_env
from .process_graph import HostPool, NodeSpec, ProcessGraph, choose_domain_id, parse_override
from .run_metadata import run_metadata
from .sim_graph import SimRun, loop_listeners, node_specs, recorded_first

CONTROLLERS = GRAPH.controllers()
#: the default run: the paper's MPC against its PI baseline (other controllers,
#: e.g. ``adaptive``, are chosen with --controllers)
PAPER_CONTROLLERS = ("mpc", "pi")
#: wall-clock budget of one run: generous, the machine may be shared
RUN_TIMEOUT_FACTOR = 10.0
RUN_TIMEOUT_MIN_S = 120.0
#: wall seconds the previous run's nodes have to leave the ROS graph
GONE_TIMEOUT_S = 20.0
#: wall seconds the graph has to come up before time starts
START_TIMEOUT_S = 60.0
#: wall seconds between the end of simulated time and stopping the nodes, for
#: the last samples to reach the recorder (local DDS delivers in milliseconds)
RECORDER_SETTLE_S = 0.2
#: the controller parameter the reference sets (its first value = the graph is up)
SETPOINT_PARAMETER = "flow_setpoints_ul_s"


@dataclass
class RunResult:
    profile: str
    controller: str
    bag: Path
    kind: str = "steps"             # the profile's kind: settling is for steps only
    figure: Path | None = None
    wall_s: float = 0.0
    sim_s: float = 0.0
    ok: bool = False
    error: str = ""
    metrics: object = None          # analysis.BagAnalysis once analysed
    steady_errors: dict = field(default_factory=dict)   # line -> uL/s per hold
    violations: int | None = None
    exit_codes: dict = field(default_factory=dict)
    #: wall seconds: start-up (until time starts), loop (simulated time
    #: running), stop (until every process has exited); see TimeSplit
    startup_s: float = 0.0
    loop_s: float = 0.0
    stop_s: float = 0.0


def _parse_args(argv, controllers=CONTROLLERS):
    ap = argparse.ArgumentParser(prog="run_experiments", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config-dir", type=Path, default=None,
                    help="folder with bench.yaml, profiles.yaml and <node>.yaml params files "
                         "(default: the installed share/<package>/config folders)")
    ap.add_argument("--profiles", default="",
                    help="comma-separated profile names (default: all in profiles.yaml)")
    default = [c for c in controllers if c in PAPER_CONTROLLERS] or list(controllers)
    ap.add_argument("--controllers", default=",".join(default),
                    help="comma-separated: " + ", ".join(controllers)
                    + f" (default: {','.join(default)}, the paper's comparison)")
    ap.add_argument("--results", type=Path, default=None,
                    help="results folder (default: results/<date-time>)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="NODE.PARAM=VALUE",
                    help="override a node parameter for every run, e.g. mpc.alpha=1.0e-6, "
                         "kalman.beta=1.0e-3, plant.seed=3 (repeatable)")
    ap.add_argument("--plant-bench", type=Path, default=None,
                    help="bench file for the plant only (robustness study: the estimator "
                         "and controllers keep the nominal bench)")
    ap.add_argument("--robustness", action="store_true",
                    help="shorthand for --plant-bench <config-dir>/bench_perturbed.yaml")
    ap.add_argument("--duration", type=float, default=None,
                    help="cut every profile to this many simulated seconds (quick runs)")
    ap.add_argument("--seed", type=int, default=0, help="plant noise seed")
    ap.add_argument("--settling-floor", type=float, default=0.15, metavar="UL_S",
                    help="settling band = max(2 %% of the step, this many uL/s); default 0.15: "
                         "the loop feeds the flow-meter noise (std 0.1 uL/s) back into the "
                         "true flows (std ~0.04 uL/s), and a band narrower than its peaks "
                         "measures the noise, not the response")
    ap.add_argument("--reanalyse", type=Path, default=None, metavar="RESULTS_DIR",
                    help="analyse the bags of an earlier results folder again (e.g. with "
                         "another --settling-floor or --flow-source) instead of running")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID for the runs (default: an inherited ROS_DOMAIN_ID, "
                         "else one private to this run, so that other graphs on the machine "
                         "stay out of the experiment)")
    ap.add_argument("--flow-source", choices=("true", "measured"), default="true",
                    help="flows for the RMSE: the plant's true flows or the noisy "
                         "measurements (default: true)")
    ap.add_argument("--fresh-processes", action="store_true",
                    help="start every node as a new process for every run (default: each "
                         "node's process is started once and runs that node afresh in "
                         "every run, which saves the start-ups)")
    ap.add_argument("--in-process", action="store_true",
                    help="step the plant, filter, controller and reference cores in this "
                         "process (no DDS; same bags, same flows per seed, ~10-50x faster): "
                         "for parameter sweeps and Monte Carlo studies")
    return ap.parse_args(argv)


def _config_file(config_dir: Path | None, package: str, name: str) -> Path:
    if config_dir is not None:
        path = config_dir / name
    else:
        from microflu_common.ros_edge import default_config_file
        path = Path(default_config_file(package, name))
    if not path.is_file():
        raise SystemExit(f"run_experiments: config file {path} not found")
    return path


def _params_file(config_dir: Path | None):
    """The params file of a graph entry (None if it has none)."""
    def find(entry):
        if entry.params_file is None:
            return None
        return _config_file(config_dir, entry.package, entry.params_file)
    return find


def _sim_run(args, profile, controller: str, duration: float, bag: Path) -> SimRun:
    cfg = args.config_dir
    nominal = _config_file(cfg, "microflu_plant", "bench.yaml")
    profiles = _config_file(cfg, "microflu_mpc", "profiles.yaml")
    meta = run_metadata(profile=profile.name, controller=controller, seed=args.seed,
                        bench_file=nominal, profiles_file=profiles,
                        plant_bench=args.plant_bench,
                        runner="in_process" if args.in_process else "graph")
    return SimRun(bag=bag, duration_s=duration, seed=args.seed, nominal_bench=nominal,
                  plant_bench=args.plant_bench or nominal, profile_file=profiles,
                  profile_name=profile.name, metadata=meta)


def _run_one(args, watcher, profile, controller: str, run_dir: Path, overrides: dict,
             index: int, total: int, graph: Graph = GRAPH,
             hosts: HostPool | None = None) -> RunResult:
    """
    Start the graph of ``controller``, play ``profile``, stop it; the bag
    goes to ``run_dir/bag`` and the logs to ``run_dir/logs``.  With ``hosts``
    the nodes run in the pool's long-lived processes (fresh nodes, the same
    command lines).
    """
    duration = (profile.duration_s if args.duration is None
                else min(args.duration, profile.duration_s))
    result = RunResult(profile=profile.name, controller=controller, bag=run_dir / "bag",
                       sim_s=duration, kind=profile.kind)
    comp = graph.sim(controller)
    specs = node_specs(comp, _sim_run(args, profile, controller, duration, result.bag),
                       _params_file(args.config_dir), overrides)
    procs = ProcessGraph(run_dir / "logs", hosts=hosts)
    watcher.sim_time_s = -1.0
    t_start = time.monotonic()
    label = f"[{index}/{total}] {profile.name} / {controller}"
    try:
        _wait_until_gone(watcher, comp)
        initial = [float(v) for v in profile.setpoints_ul_s(0.0)]
        for entry in comp.nodes:
            if entry.role == "plant":     # the clock: time starts once the loop is up
                _wait_until_up(procs, watcher, comp, initial)
            procs.start(specs[entry.name])
        t_loop = _follow(procs, watcher, duration, label, t_start)
        result.startup_s = t_loop - t_start
        watcher.spin(RECORDER_SETTLE_S)  # let the last samples reach the recorder
        t_stop = time.monotonic()
        result.loop_s = t_stop - t_loop
        result.exit_codes = _stop(procs, comp)
        result.stop_s = time.monotonic() - t_stop
        bad = {k: v for k, v in result.exit_codes.items() if v not in (0, None)}
        if bad:
            raise RuntimeError(f"nodes exited with errors {bad}")
        result.ok = True
    except RuntimeError as exc:
        result.error = str(exc)
        tails = "\n".join(f"--- {name}.log (last lines)\n{procs.log_tail(name)}"
                          for name in procs.procs)
        print(f"{label}: FAILED: {exc}\n{tails}", file=sys.stderr, flush=True)
    finally:
        procs.close()
        result.wall_s = time.monotonic() - t_start
    return result


def _stop(procs: ProcessGraph, comp: Composition) -> dict:
    """
    Stop the run's nodes: the loop's at once (simulated time is over, none
    of them is doing anything), the recorder once they have gone, so that it
    finishes the bag with everything they published.
    """
    (recorder,) = comp.role("recorder")
    loop = [name for name in comp.stop_order if name != recorder.name]
    codes = procs.stop_together(loop)
    codes.update(procs.stop([recorder.name]))
    return codes


def _wait_until_gone(watcher, comp: Composition) -> None:
    """
    Until no node of ``comp`` is in the ROS graph any more: the previous
    run's nodes must have left it, or the readiness checks below would count
    their subscriptions (same names) and time could start before the new
    recorder listens.

    Raises
    ------
    RuntimeError
        They are still there after GONE_TIMEOUT_S (another graph on this ROS
        domain: use --domain-id).

    """
    (recorder,) = comp.role("recorder")
    deadline = time.monotonic() + GONE_TIMEOUT_S
    while True:
        present = watcher.present(comp.start_order, recorder.name)
        if not present:
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"nodes {present} are still in the ROS graph "
                               f"{GONE_TIMEOUT_S:.0f} s after the previous run: another "
                               "graph on this ROS domain? (use --domain-id)")
        watcher.spin(0.02)


def _wait_until_up(procs: ProcessGraph, watcher, comp: Composition, initial) -> None:
    """
    Until the loop listens on flow_rates, the recorder has subscribed to
    the loop's topics (they must be in the bag from their first message) and
    the controller holds the profile's first setpoints; the recorder
    subscribes to the plant's topics once it sees their publishers, which the
    plant's start_wait_s leaves time for.

    Raises
    ------
    RuntimeError
        A node exited, or the graph was not up within START_TIMEOUT_S.

    """
    listeners = loop_listeners(comp)
    first = recorded_first(comp)
    (recorder,) = comp.role("recorder")
    wanted = [round(v, 9) for v in initial]

    def ready() -> bool:
        if watcher.subscribers(FLOW_RATES) < listeners:
            return False
        if not watcher.recorder_listens(first, recorder.name):
            return False
        value = watcher.parameter(f"/{comp.controller}", SETPOINT_PARAMETER)
        return value is not None and [round(float(v), 9) for v in value] == wanted

    deadline = time.monotonic() + START_TIMEOUT_S
    while not ready():
        _raise_on_exit(procs)
        if time.monotonic() > deadline:
            raise RuntimeError(f"the graph did not come up within {START_TIMEOUT_S:.0f} s "
                               "(see logs)")
        watcher.spin(0.1)


def _follow(procs: ProcessGraph, watcher, duration: float, label: str,
            t_start: float) -> float:
    """
    Until simulated time reaches ``duration``, with a progress line;
    returns the wall time (``time.monotonic``) at which simulated time was
    first seen past 0 (the end of the start-up).

    Raises
    ------
    RuntimeError
        A node exited, or the run took longer than its wall-clock budget.

    """
    timeout = max(RUN_TIMEOUT_MIN_S, RUN_TIMEOUT_FACTOR * duration)
    last_print = 0.0
    t_sim0 = time.monotonic()
    t_moved = None
    while watcher.sim_time_s < duration - 1e-6:
        _raise_on_exit(procs)
        now = time.monotonic()
        if t_moved is None and watcher.sim_time_s > 0:
            t_moved = now
        if now - t_start > timeout:
            raise RuntimeError(f"timed out after {timeout:.0f} s wall at simulated "
                               f"t = {watcher.sim_time_s:.2f} s")
        if now - last_print > 1.0:
            last_print = now
            _progress(label, watcher.sim_time_s, duration, now - t_sim0)
        watcher.spin(0.05)
    _progress(label, duration, duration, time.monotonic() - t_sim0, final=True)
    return t_moved if t_moved is not None else time.monotonic()


def time_split(results, runs_wall_s: float, analysis_s: float) -> str:
    """
    Where the wall time went: start-up (processes up and discovered until
    time starts), loop (simulated time running), stop (processes exiting),
    the rest of the runs (between them) and the analysis (metrics, figures,
    report) left after the runs (each run of the node graph is analysed while
    the next one starts).
    """
    startup = sum(r.startup_s for r in results)
    loop = sum(r.loop_s for r in results)
    stop = sum(r.stop_s for r in results)
    other = max(runs_wall_s - startup - loop - stop, 0.0)
    total = runs_wall_s + analysis_s
    parts = [("start-up", startup), ("loop", loop), ("stop", stop), ("between runs", other),
             ("analysis", analysis_s)]
    return "time split: " + ", ".join(
        f"{name} {sec:.1f} s ({100 * sec / total:.0f} %)" if total > 0 else f"{name} 0 s"
        for name, sec in parts) + f"; total {total:.1f} s wall"


def _raise_on_exit(graph: ProcessGraph) -> None:
    dead = graph.failed()
    if dead:
        raise RuntimeError(f"nodes exited early: {dead}")


def _progress(label: str, sim_s: float, duration: float, wall_s: float,
              final: bool = False) -> None:
    sim_s = max(sim_s, 0.0)
    speed = sim_s / wall_s if wall_s > 0 else 0.0
    end = "\n" if final else "\r"
    print(f"{label}: t = {sim_s:6.1f} / {duration:.1f} s simulated, "
          f"{speed:5.1f}x real time   ", end=end, flush=True)


def _check_args(args, controllers) -> tuple[dict, list[str], list[str], dict]:
    """
    Validate everything before anything starts: benches, profiles,
    controllers, overrides, domain id.  Returns (profiles, profile names,
    controllers, overrides); SystemExit with the reason otherwise.
    """
    from microflu_mpc.profiles import load_profiles
    from microflu_plant.bench import load_bench

    if args.robustness and args.plant_bench is None:
        args.plant_bench = _config_file(args.config_dir, "microflu_plant", "bench_perturbed.yaml")
    nominal = load_bench(_config_file(args.config_dir, "microflu_plant", "bench.yaml"))
    if args.plant_bench is not None:
        plant_bench = load_bench(args.plant_bench)  # validate before anything starts
        if plant_bench.n_lines != nominal.n_lines:
            raise SystemExit("run_experiments: --plant-bench has "
                             f"{plant_bench.n_lines} lines, the nominal bench {nominal.n_lines}")
    profiles = load_profiles(_config_file(args.config_dir, "microflu_mpc", "profiles.yaml"),
                             nominal.n_lines)
    names = [p for p in args.profiles.split(",") if p] or list(profiles)
    unknown = [p for p in names if p not in profiles]
    if unknown:
        raise SystemExit(f"run_experiments: unknown profile(s) {unknown}; "
                         f"profiles.yaml has {list(profiles)}")
    chosen = [c for c in args.controllers.split(",") if c]
    if not chosen or any(c not in controllers for c in chosen):
        raise SystemExit(f"run_experiments: --controllers takes {controllers}, "
                         f"got '{args.controllers}'")
    overrides: dict = {}
    try:
        for text in args.overrides:
            node, param, value = parse_override(text)
            overrides.setdefault(node, {})[param] = value
    except ValueError as exc:
        raise SystemExit(f"run_experiments: {exc}") from None
    try:
        domain, why = choose_domain_id(args.domain_id)
    except ValueError as exc:
        raise SystemExit(f"run_experiments: {exc}") from None
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    print(f"ROS domain {domain} ({why})", flush=True)
    return profiles, names, chosen, overrides


def main(argv=None, graph: Graph = GRAPH) -> int:
    """
    The command (see the module docstring); ``graph`` is the node graph
    to run (the product's, or one with extra entries, e.g. a controller under
    test).
    """
    args = _parse_args(sys.argv[1:] if argv is None else argv, graph.controllers())
    profiles, names, controllers, overrides = _check_args(args, graph.controllers())
    if args.reanalyse is not None:
        results, results_dir, runs_wall = _recorded_runs(args.reanalyse, names, controllers,
                                                         profiles, args)
        return _report(results, results_dir, runs_wall, args)
    results_dir = args.results or Path("results") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    results_dir.mkdir(parents=True, exist_ok=True)
    how = "in process" if args.in_process else "through the node graph"
    print(f"run_experiments: {len(names)} profiles x {len(controllers)} controllers {how} "
          f"-> {results_dir}", flush=True)
    plan = []
    for profile_name in names:
        for controller in controllers:
            run_dir = results_dir / f"{profile_name}_{controller}"
            if run_dir.exists():
                raise SystemExit(f"run_experiments: {run_dir} exists; choose a new "
                                 "--results folder")
            plan.append((profiles[profile_name], controller, run_dir))
    t0 = time.monotonic()
    results = _run_all(args, plan, overrides, graph)
    return _report(results, results_dir, time.monotonic() - t0, args)


def _run_all(args, plan, overrides: dict, graph: Graph) -> list[RunResult]:
    """Every (profile, controller, run folder) of ``plan``, in order."""
    results: list[RunResult] = []
    if args.in_process:
        for profile, controller, run_dir in plan:
            results.append(_run_in_process(args, profile, controller, run_dir, overrides,
                                           len(results) + 1, len(plan), graph))
        return results
    from .graph_watch_node import GraphWatch
    saved_env = {v: os.environ.get(v) for v in PROFILE_VARIABLES}   # given back at the end
    if plan:    # before any participant (hosts, watcher) exists
        print(discovery_env(plan[0][2].parent, os.environ), flush=True)
    hosts = None
    if not args.fresh_processes and plan:
        hosts = HostPool(plan[0][2].parent / "hosts")
        hosts.prestart(NodeSpec.of(entry) for entry in _plan_entries(plan, graph))
    watcher = GraphWatch()
    # each run is analysed in a thread while the next one starts (its
    # start-up mostly waits on discovery); _report analyses what is left
    analyst = ThreadPoolExecutor(max_workers=1, thread_name_prefix="analysis")
    analyses = []
    try:
        for profile, controller, run_dir in plan:
            result = _run_one(args, watcher, profile, controller, run_dir, overrides,
                              len(results) + 1, len(plan), graph, hosts)
            results.append(result)
            if result.ok:
                analyses.append(analyst.submit(_analyse_run, result, args))
    finally:
        watcher.close()
        if hosts is not None:
            hosts.close()
        analyst.shutdown(wait=True)
        for name, value in saved_env.items():   # a caller's later participants: its own
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    for done in analyses:
        done.result()           # an error of the analysis is raised as if it ran here
    return results


def _analyse_run(result: RunResult, args) -> None:
    from .experiment_report import analyse_run
    analyse_run(result, _config_file(args.config_dir, "microflu_plant", "bench.yaml"), args)


def _plan_entries(plan, graph: Graph) -> list:
    """Every node of the plan's graphs, once, in start order."""
    entries = {}
    for _, controller, _ in plan:
        for entry in graph.sim(controller).nodes:
            entries.setdefault(entry.name, entry)
    return list(entries.values())


def _run_in_process(args, profile, controller: str, run_dir: Path, overrides: dict,
                    index: int, total: int, graph: Graph = GRAPH) -> RunResult:
    """
    The run of :func:`_run_one` with the cores stepped in this process
    (:mod:`microflu_experiments.inprocess`); the bag goes to ``run_dir/bag``.
    """
    from .inprocess import Loop
    duration = (profile.duration_s if args.duration is None
                else min(args.duration, profile.duration_s))
    result = RunResult(profile=profile.name, controller=controller, bag=run_dir / "bag",
                       sim_s=duration, kind=profile.kind)
    t_start = time.monotonic()
    label = f"[{index}/{total}] {profile.name} / {controller}"
    try:
        run = _sim_run(args, profile, controller, duration, result.bag)
        loop = Loop(graph.sim(controller), run, _params_file(args.config_dir), overrides)
        result.startup_s = time.monotonic() - t_start
        done = loop.execute()
        result.loop_s = done.wall_s
        result.ok = True
        _progress(label, done.sim_s, duration, done.wall_s, final=True)
    except (ValueError, RuntimeError, OSError) as exc:
        result.error = str(exc)
        print(f"{label}: FAILED: {exc}", file=sys.stderr, flush=True)
    finally:
        result.wall_s = time.monotonic() - t_start
    return result


def _recorded_runs(results_dir: Path, names, controllers, profiles, args):
    """The runs of an earlier results folder, for --reanalyse."""
    import json
    if not (results_dir / "results.json").is_file():
        raise SystemExit(f"run_experiments: {results_dir} has no results.json: not a "
                         "results folder of run_experiments")
    earlier = json.loads((results_dir / "results.json").read_text())
    if args.plant_bench is None and earlier.get("plant_bench"):
        args.plant_bench = Path(earlier["plant_bench"])
    results = []
    for run in earlier["runs"]:
        if run["profile"] not in names or run["controller"] not in controllers:
            continue
        bag = results_dir / f"{run['profile']}_{run['controller']}" / "bag"
        ok = run["ok"] or run["error"].startswith(("analysis failed", "constraints not"))
        results.append(RunResult(profile=run["profile"], controller=run["controller"],
                                 bag=bag, wall_s=run["wall_s"], sim_s=run["sim_s"],
                                 ok=ok and bag.is_dir(), error="" if ok else run["error"],
                                 kind=profiles[run["profile"]].kind))
    if not results:
        raise SystemExit(f"run_experiments: no run of {names} x {controllers} in {results_dir}")
    print(f"run_experiments: re-analysing {len(results)} recorded runs in {results_dir}",
          flush=True)
    return results, results_dir, earlier.get("runs_wall_s", 0.0)


def _report(results, results_dir: Path, runs_wall: float, args) -> int:
    from .experiment_report import analyse_runs, write_report
    t0 = time.monotonic()
    violations = analyse_runs(results, _config_file(args.config_dir, "microflu_plant",
                                                    "bench.yaml"), args)
    report = write_report(results, results_dir, runs_wall, args)
    print(f"report: {report}")
    print(time_split(results, runs_wall, time.monotonic() - t0), flush=True)
    failed = [r for r in results if not r.ok]
    if failed:
        print(f"run_experiments: {len(failed)} run(s) failed: "
              + ", ".join(f"{r.profile}/{r.controller} ({r.error})" for r in failed))
    if violations:
        print(f"run_experiments: {violations} constraint violation(s)")
    return 1 if failed or violations else 0


if __name__ == "__main__":
    raise SystemExit(main())
