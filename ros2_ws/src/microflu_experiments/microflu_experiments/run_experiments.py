"""run_experiments: the paper's experiments through the real node graph.

For each setpoint profile (``config/profiles.yaml``) and each controller
(MPC with the Kalman filter, PI on the measured flows) it starts the graph as
separate processes in simulated time -- recorder, estimator (MPC only),
controller, reference player, plant -- runs the profile, stops everything
cleanly, and keeps one MCAP bag per run under the results folder.  Then it
analyses the bags into the paper's Table 1 (RMSE of every line, MPC against
PI, per profile), settling times and constraint checks, writes a figure per
run and a Markdown report, and exits non-zero if any run failed or any
constraint was violated.

    run_experiments --config-dir config [--profiles different_steps,triangle]
                    [--controllers mpc,pi] [--set mpc.alpha=1.0e-6 ...]
                    [--plant-bench config/bench_perturbed.yaml] [--duration 5]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .process_graph import NodeSpec, ProcessGraph, parse_override

CONTROLLERS = ("mpc", "pi")
#: wall-clock budget of one run: generous, the machine may be shared
RUN_TIMEOUT_FACTOR = 10.0
RUN_TIMEOUT_MIN_S = 120.0
#: wall seconds the plant waits, once the loop and the recorder listen, before
#: time starts, so that the new subscriptions are matched
START_WAIT_S = 0.5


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


def _parse_args(argv):
    ap = argparse.ArgumentParser(prog="run_experiments", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config-dir", type=Path, default=None,
                    help="folder with bench.yaml, profiles.yaml and <node>.yaml params files "
                         "(default: the installed share/<package>/config folders)")
    ap.add_argument("--profiles", default="",
                    help="comma-separated profile names (default: all in profiles.yaml)")
    ap.add_argument("--controllers", default="mpc,pi", help="comma-separated: mpc, pi")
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
                    help="ROS_DOMAIN_ID for the runs (default: inherited); use a free one to "
                         "keep other graphs on the network out of the experiment")
    ap.add_argument("--flow-source", choices=("true", "measured"), default="true",
                    help="flows for the RMSE: the plant's true flows or the noisy "
                         "measurements (default: true)")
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


class _Watcher:
    """A small rclpy node in the runner: sim time, graph readiness, setpoints."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from microflu_common.ros_edge import CLOCK_QOS
        from rosgraph_msgs.msg import Clock

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("experiment_runner", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_time_s = -1.0
        self.node.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)
        self._param_clients = {}

    def _on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.02, end - time.monotonic())))
            if time.monotonic() >= end:
                return

    def subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def subscribed_by(self, topic: str, node_names) -> bool:
        """Whether one of ``node_names`` has a subscription on ``topic``."""
        return any(i.node_name in node_names
                   for i in self.node.get_subscriptions_info_by_topic(topic))

    def parameter(self, node_name: str, param: str):
        """Current value of a remote parameter, or None if not reachable yet."""
        from rclpy.parameter_client import AsyncParameterClient
        client = self._param_clients.get(node_name)
        if client is None:
            client = AsyncParameterClient(self.node, node_name)
            self._param_clients[node_name] = client
        if not client.services_are_ready():
            return None
        future = client.get_parameters([param])
        end = time.monotonic() + 2.0
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        if not future.done() or future.result() is None or not future.result().values:
            return None
        from rclpy.parameter import parameter_value_to_python
        return parameter_value_to_python(future.result().values[0])

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        self._rclpy.try_shutdown(context=self.context)


def _run_one(args, watcher: _Watcher, profile, controller: str, run_dir: Path,
             overrides: dict, index: int, total: int) -> RunResult:
    duration = profile.duration_s if args.duration is None else min(args.duration,
                                                                     profile.duration_s)
    bag = run_dir / "bag"
    result = RunResult(profile=profile.name, controller=controller, bag=bag, sim_s=duration,
                       kind=profile.kind)
    cfg = args.config_dir
    nominal_bench = _config_file(cfg, "microflu_plant", "bench.yaml")
    plant_bench = args.plant_bench or nominal_bench
    sim = {"use_sim_time": True}

    def spec(package, executable, name, params_file, **params):
        merged = dict(params)
        merged.update(overrides.get(name, {}))
        return NodeSpec(package, executable, name, params_file, merged)

    specs = {
        "recorder": spec("microflu_experiments", "recorder", "recorder",
                         _config_file(cfg, "microflu_experiments", "recorder.yaml"),
                         bag_path=str(bag), **sim),
        "plant": spec("microflu_plant", "plant_node", "plant",
                      _config_file(cfg, "microflu_plant", "plant.yaml"),
                      bench_file=str(plant_bench), clock_mode="sim", lockstep=True,
                      sim_duration_s=float(duration), seed=args.seed,
                      start_wait_s=START_WAIT_S,
                      # flow_rates: recorder + PI, or recorder + estimator + MPC
                      min_listeners=3 if controller == "mpc" else 2, min_state_listeners=1,
                      lockstep_ack_topics=["reference_ack"]),
        controller: spec("microflu_mpc", f"{controller}_node", controller,
                         _config_file(cfg, "microflu_mpc", f"{controller}.yaml"),
                         bench_file=str(nominal_bench), **sim),
        "reference": spec("microflu_mpc", "reference_node", "reference",
                          _config_file(cfg, "microflu_mpc", "reference.yaml"),
                          profile_file=str(_config_file(cfg, "microflu_mpc", "profiles.yaml")),
                          profile_name=profile.name, controller_node=f"/{controller}",
                          lockstep=True, bench_file=str(nominal_bench), **sim),
    }
    if controller == "mpc":
        # in lockstep a measurement may overtake the command that produced
        # it: let the filter wait for it as long as it takes (it never waits
        # when the command is in)
        specs["kalman"] = spec("microflu_estimator", "kalman_node", "kalman",
                               _config_file(cfg, "microflu_estimator", "kalman.yaml"),
                               bench_file=str(nominal_bench), command_wait_s=1.0, **sim)
    graph = ProcessGraph(run_dir / "logs")
    watcher.sim_time_s = -1.0
    t_start = time.monotonic()
    label = f"[{index}/{total}] {profile.name} / {controller}"
    try:
        order = ["recorder"] + (["kalman"] if controller == "mpc" else []) + [controller,
                                                                                "reference"]
        for name in order:
            graph.start(specs[name])
        # time starts only when the loop listens and the first setpoint is in;
        # the recorder subscribes when it discovers the plant's publishers,
        # which the plant's start_wait_s leaves time for
        listeners = 1  # the estimator (MPC) or the PI controller
        initial = [float(v) for v in profile.setpoints_ul_s(0.0)]

        # the recorder subscribes to a topic once it sees its publisher: the
        # loop's topics must be in the bag from their first message
        from .recorder_node import taps_node_name
        recorder_nodes = {"recorder", taps_node_name("recorder")}
        recorded_first = ["/pressure_commands", "/flow_setpoints"] + (
            ["/state_estimate", "/flow_estimate"] if controller == "mpc" else [])

        def ready() -> bool:
            if watcher.subscribers("flow_rates") < listeners:
                return False
            if not all(watcher.subscribed_by(t, recorder_nodes) for t in recorded_first):
                return False
            value = watcher.parameter(f"/{controller}", "flow_setpoints_ul_s")
            return value is not None and [round(float(v), 9) for v in value] == \
                [round(v, 9) for v in initial]

        deadline = time.monotonic() + 60.0
        while not ready():
            _raise_on_exit(graph)
            if time.monotonic() > deadline:
                raise RuntimeError("the graph did not come up within 60 s (see logs)")
            watcher.spin(0.1)
        graph.start(specs["plant"])
        timeout = max(RUN_TIMEOUT_MIN_S, RUN_TIMEOUT_FACTOR * duration)
        last_print = 0.0
        t_sim0 = time.monotonic()
        while watcher.sim_time_s < duration - 1e-6:
            _raise_on_exit(graph)
            now = time.monotonic()
            if now - t_start > timeout:
                raise RuntimeError(f"timed out after {timeout:.0f} s wall at simulated "
                                   f"t = {watcher.sim_time_s:.2f} s")
            if now - last_print > 1.0:
                last_print = now
                _progress(label, watcher.sim_time_s, duration, now - t_sim0)
            watcher.spin(0.05)
        _progress(label, duration, duration, time.monotonic() - t_sim0, final=True)
        watcher.spin(0.5)  # let the last samples reach the recorder
        stop_order = ["reference", controller] + (["kalman"] if controller == "mpc" else []) \
            + ["plant", "recorder"]
        result.exit_codes = graph.stop(stop_order)
        bad = {k: v for k, v in result.exit_codes.items() if v not in (0, None)}
        if bad:
            raise RuntimeError(f"nodes exited with errors {bad}")
        result.ok = True
    except RuntimeError as exc:
        result.error = str(exc)
        tails = "\n".join(f"--- {name}.log (last lines)\n{graph.log_tail(name)}"
                          for name in graph.procs)
        print(f"{label}: FAILED: {exc}\n{tails}", file=sys.stderr, flush=True)
    finally:
        graph.close()
        result.wall_s = time.monotonic() - t_start
    return result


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


def main(argv=None) -> int:
    args = _parse_args(sys.argv[1:] if argv is None else argv)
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
    controllers = [c for c in args.controllers.split(",") if c]
    if not controllers or any(c not in CONTROLLERS for c in controllers):
        raise SystemExit(f"run_experiments: --controllers takes {CONTROLLERS}, "
                         f"got '{args.controllers}'")
    overrides: dict = {}
    try:
        for text in args.overrides:
            node, param, value = parse_override(text)
            overrides.setdefault(node, {})[param] = value
    except ValueError as exc:
        raise SystemExit(f"run_experiments: {exc}") from None
    if args.domain_id is not None:
        if not 0 <= args.domain_id <= 232:
            raise SystemExit(f"run_experiments: --domain-id must be 0..232, got {args.domain_id}")
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    if args.reanalyse is not None:
        results, results_dir, runs_wall = _recorded_runs(args.reanalyse, names, controllers,
                                                         profiles, args)
        return _report(results, results_dir, runs_wall, args)
    results_dir = args.results or Path("results") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    results_dir.mkdir(parents=True, exist_ok=True)
    print(f"run_experiments: {len(names)} profiles x {len(controllers)} controllers -> "
          f"{results_dir}", flush=True)

    watcher = _Watcher()
    results: list[RunResult] = []
    t0 = time.monotonic()
    try:
        total = len(names) * len(controllers)
        for profile_name in names:
            for controller in controllers:
                index = len(results) + 1
                run_dir = results_dir / f"{profile_name}_{controller}"
                if run_dir.exists():
                    raise SystemExit(f"run_experiments: {run_dir} exists; choose a new "
                                     "--results folder")
                results.append(_run_one(args, watcher, profiles[profile_name], controller,
                                        run_dir, overrides, index, total))
    finally:
        watcher.close()
    runs_wall = time.monotonic() - t0
    return _report(results, results_dir, runs_wall, args)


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
    violations = analyse_runs(results, _config_file(args.config_dir, "microflu_plant",
                                                    "bench.yaml"), args)
    report = write_report(results, results_dir, runs_wall, args)
    print(f"report: {report}")
    failed = [r for r in results if not r.ok]
    if failed:
        print(f"run_experiments: {len(failed)} run(s) failed: "
              + ", ".join(f"{r.profile}/{r.controller} ({r.error})" for r in failed))
    if violations:
        print(f"run_experiments: {violations} constraint violation(s)")
    return 1 if failed or violations else 0


if __name__ == "__main__":
    raise SystemExit(main())
