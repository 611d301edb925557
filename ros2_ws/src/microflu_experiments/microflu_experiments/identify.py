"""identify: the one identification command (issue 12, part 4).

    identify [--plant-bench FILE] [--results DIR] [--set node.param=value ...]
             [--config-dir DIR] [--profiles a,b] [--duration S] [--seed N]
             [--domain-id N] [--fresh-processes] [--no-experiments]

1. **Excitation experiment** on the simulated bench, through the graph
   (:meth:`microflu_common.graph.Graph.identification`: recorder, excitation,
   plant in lockstep on ``--plant-bench``, the "rig"); the bag goes to
   ``DIR/identification/bag``, the logs next to it.
2. **Fit** (:func:`microflu_experiments.identification.fit_bags`) against
   the nominal bench; ``DIR/bench_identified.yaml``,
   ``DIR/identification_report.md``, ``DIR/validation.png`` and the numbers
   in ``DIR/identification.json``.  Data the
   fit refuses: one line naming what is missing, status 2, no bench file.
3. **The paper's experiments** again (:func:`run_experiments.main` with the
   graph description), the plant on ``--plant-bench`` throughout:
   ``DIR/nominal`` (MPC and filter on the nominal file, and the PI) and
   ``DIR/identified`` (MPC and filter on the identified file); then Table 1
   with the three side by side (``DIR/table1.txt``).

``--set node.param=value`` goes to the node of that name in every graph it
is part of (``excitation.*`` to the excitation only).  No rclpy here: the
nodes are processes (:mod:`microflu_experiments.process_graph`) and the
command waits for the excitation to exit by itself once its schedule is
played.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

from microflu_common.graph import GRAPH, Composition, Graph
from microflu_common.topics import FLOW_RATES, PLANT_STATE

from .process_graph import NodeSpec, ProcessGraph, choose_domain_id, parse_override

#: wall seconds the graph has to come up, and per simulated second at least
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_FACTOR = 10.0
#: wall seconds the plant waits, once the loop listens, before time starts
START_WAIT_S = 1.0
IDENTIFIED = "bench_identified.yaml"
SUMMARY = "identification.json"


class IdentifyError(RuntimeError):
    """A step of the command failed; the message says which and why."""


def _parse_args(argv):
    ap = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant-bench", type=Path, default=None,
                    help="bench file of the simulated 'rig' (default: the nominal bench)")
    ap.add_argument("--results", type=Path, default=None,
                    help="results folder (default: results/identify-<date-time>)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="NODE.PARAM=VALUE",
                    help="a node parameter, e.g. excitation.mode=one_at_a_time, plant.seed=3, "
                         "mpc.alpha=1.0e-6 (repeatable)")
    ap.add_argument("--config-dir", type=Path, default=None,
                    help="folder with bench.yaml, profiles.yaml and the params files "
                         "(default: the installed share/<package>/config folders)")
    ap.add_argument("--profiles", default="", help="profiles of the experiments (default all)")
    ap.add_argument("--duration", type=float, default=None,
                    help="cut every profile of the experiments to this many simulated seconds")
    ap.add_argument("--seed", type=int, default=0,
                    help="plant noise seed (excitation and experiments)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID of every graph (default: an inherited ROS_DOMAIN_ID, "
                         "else one private to this run, so that other graphs on the machine "
                         "stay out of the excitation and the experiments)")
    ap.add_argument("--fresh-processes", action="store_true",
                    help="run_experiments --fresh-processes: a new process per node and run")
    ap.add_argument("--no-experiments", action="store_true",
                    help="stop after the fit (no closed-loop experiments)")
    return ap.parse_args(argv)


def config_file(config_dir: Path | None, package: str, name: str) -> Path:
    """``config_dir/name`` or the installed ``share/<package>/config/name``.

    Raises
    ------
    IdentifyError
        The file does not exist.
    """
    if config_dir is not None:
        path = (Path(config_dir) / name).resolve()
    else:
        from microflu_common.ros_edge import default_config_file
        path = Path(default_config_file(package, name))
    if not path.is_file():
        raise IdentifyError(f"config file {path} not found")
    return path


def split_overrides(texts) -> dict:
    """``["node.param=value", ...]`` -> ``{node: {param: value}}``.

    Raises
    ------
    IdentifyError
        A text that is not ``node.param=value``; the message quotes it.
    """
    out: dict = {}
    for text in texts:
        try:
            node, param, value = parse_override(text)
        except ValueError as exc:
            raise IdentifyError(str(exc)) from None
        if value == [] or value == "[]":
            raise IdentifyError(f"override '{text}': an empty list cannot be passed on a "
                                "ROS command line (rclpy reads it as unset); put it in the "
                                "node's params file instead")
        out.setdefault(node, {})[param] = value
    return out


def excitation_duration_s(params_file: Path, bench, overrides: dict) -> tuple[float, float]:
    """(schedule duration, sample time) of the excitation the node will play:
    its table's defaults, the params file, then the overrides.

    Raises
    ------
    ValueError
        A value the table or the design refuses (the message names it).
    """
    from microflu_common.param_docs import file_values

    from .excitation import design_schedule
    from .excitation_params import TABLE, design_from_values
    values = TABLE.defaults(bench)
    values.update(file_values(params_file.read_text(), str(params_file)))
    values.update({k: v for k, v in overrides.items() if k in TABLE})
    design = design_from_values(TABLE.check(values, bench.n_lines), bench.n_lines)
    return design_schedule(design).duration_s, design.sample_time_s


def identification_specs(comp: Composition, *, bag: Path, nominal: Path, plant_bench: Path,
                         duration_s: float, seed: int, params_file, overrides: dict
                         ) -> dict[str, NodeSpec]:
    """The processes of the simulated identification graph, by role: recorder
    (the bag), excitation (lockstep, nominal bench for the lines and limits),
    plant (lockstep on the rig's bench, stops at the schedule's end, waits for
    every flow_rates and plant_state listener)."""
    sim = {"use_sim_time": True}
    by_role = {
        "recorder": {"bag_path": str(bag), **sim},
        "excitation": {"bench_file": str(nominal), "lockstep": True, **sim},
        "plant": {"bench_file": str(plant_bench), "clock_mode": "sim", "lockstep": True,
                  "sim_duration_s": float(duration_s), "seed": int(seed),
                  "start_wait_s": START_WAIT_S,
                  "min_listeners": comp.listeners(FLOW_RATES),
                  "min_state_listeners": comp.listeners(PLANT_STATE)},
    }
    specs = {}
    for entry in comp.nodes:
        params = dict(by_role[entry.role])
        params.update(overrides.get(entry.name, {}))
        specs[entry.name] = NodeSpec.of(entry, params_file(entry), params)
    return specs


def _wait_for(predicate, procs: ProcessGraph, timeout_s: float, what: str,
              allowed_exit: str = "") -> None:
    """Poll ``predicate`` until true; IdentifyError if a node other than
    ``allowed_exit`` exits or ``timeout_s`` wall seconds pass."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        dead = {k: v for k, v in procs.failed().items() if k != allowed_exit}
        if dead:
            raise IdentifyError(f"{what}: nodes exited early {dead}")
        if time.monotonic() > deadline:
            raise IdentifyError(f"{what}: not within {timeout_s:.0f} s wall")
        time.sleep(0.05)


def run_excitation(comp: Composition, specs: dict, log_dir: Path, duration_s: float) -> float:
    """Start the identification graph, wait until the excitation has played
    its schedule and exited 0, stop the rest; returns the wall seconds.

    Raises
    ------
    IdentifyError
        A node failed or the run took too long; the log tails are in the message.
    """
    procs = ProcessGraph(log_dir)
    (exc,) = comp.role("excitation")
    t0 = time.monotonic()
    try:
        for entry in comp.nodes:
            procs.start(specs[entry.name])
            if entry.ready_line:
                log = log_dir / f"{entry.name}.log"
                _wait_for(lambda: entry.ready_line in _tail_text(log), procs,
                          START_TIMEOUT_S, f"{entry.name} start-up")
            if entry is exc:
                check_announced_duration(_tail_text(log_dir / f"{exc.name}.log"), duration_s)
        budget = START_TIMEOUT_S + max(60.0, RUN_TIMEOUT_FACTOR * duration_s)
        _wait_for(lambda: procs.procs[exc.name].poll() is not None, procs, budget,
                  f"excitation run ({duration_s:g} s simulated)", allowed_exit=exc.name)
        code = procs.procs[exc.name].returncode
        codes = procs.stop(list(comp.stop_order))
        bad = {k: v for k, v in codes.items() if v not in (0, None)}
        if code != 0 or bad:
            raise IdentifyError(f"excitation run: exit codes {codes}")
    except IdentifyError as exc_:
        tails = "\n".join(f"--- {n}.log\n{procs.log_tail(n)}" for n in procs.procs)
        raise IdentifyError(f"{exc_}\n{tails}") from None
    finally:
        procs.close()
    return time.monotonic() - t0


def check_announced_duration(log_text: str, duration_s: float) -> None:
    """The excitation's ready line says how long its schedule is; the plant
    was set to stop then.  IdentifyError if they differ (a parameter the node
    did not take as this command read it), before time starts."""
    found = re.search(r"excitation ready: \d+ commands over ([0-9.eE+-]+) s", log_text)
    if found is None or abs(float(found.group(1)) - duration_s) > 1e-5:
        said = found.group(1) if found else "nothing"
        raise IdentifyError(f"the excitation announces {said} s of schedule, the plant was set "
                            f"to stop at {duration_s:g} s: a parameter the node did not take "
                            "as given")


def _tail_text(path: Path) -> str:
    """The log without its first line (the command line the launcher wrote)."""
    try:
        return path.read_text(errors="replace").partition("\n")[2]
    except OSError:
        return ""


def fit_bench(bag: Path, nominal: Path, out_dir: Path) -> Path:
    """Fit the bag against the nominal bench and write the identified bench,
    the report and the figure into ``out_dir``; the bench file's path.

    Raises
    ------
    IdentificationError
        The data cannot support a fit (nothing is written).
    """
    from .identification import fit_bags
    t0 = time.monotonic()
    result = fit_bags([bag], nominal, progress=lambda text: print(f"fit: {text}", flush=True))
    result.write(out_dir, nominal)
    (out_dir / SUMMARY).write_text(json.dumps(fit_summary(result), indent=1))
    print(f"fit: done in {time.monotonic() - t0:.1f} s -> {out_dir / IDENTIFIED}", flush=True)
    return out_dir / IDENTIFIED


def fit_summary(result) -> dict:
    """The fitted numbers of an ``IdentificationResult`` as plain JSON
    (``DIR/identification.json``, what scripts compare against a rig's truth)."""
    hyd = result.hydraulics
    return {
        "lines": list(result.line_names),
        "regulators": [{"order": r.order, "coefficients": list(r.coefficients),
                        "std_errors": list(r.std_errors)} for r in result.regulators],
        "r_line_pa_s_m3": list(hyd.r_line), "r_line_se_pa_s_m3": list(hyd.r_line_se),
        "r_out_pa_s_m3": hyd.r_out, "r_out_se_pa_s_m3": hyd.r_out_se,
        "validation_fit_pct": dict(result.validation_fit_pct),
        "fit_seconds": result.fit_seconds, "n_samples": result.n_samples}


#: the controller whose model is identified, and the baseline it is compared with
MODEL_CONTROLLER, BASELINE = "mpc", "pi"


def experiment_argv(args, results: Path, controllers: str, overrides: list[str]) -> list[str]:
    """run_experiments' command line for one set of runs on the rig's bench."""
    argv = ["--results", str(results), "--controllers", controllers, "--seed", str(args.seed),
            "--plant-bench", str(args.plant_bench)]
    if args.config_dir is not None:
        argv += ["--config-dir", str(args.config_dir)]
    if args.profiles:
        argv += ["--profiles", args.profiles]
    if args.duration is not None:
        argv += ["--duration", str(args.duration)]
    if args.domain_id is not None:
        argv += ["--domain-id", str(args.domain_id)]
    if getattr(args, "fresh_processes", False):
        argv.append("--fresh-processes")
    for text in overrides:
        argv += ["--set", text]
    return argv


def run_paper_experiments(args, identified: Path, graph: Graph = GRAPH) -> dict[str, Path]:
    """Table-1 runs on the rig's bench: MPC (and filter) on the nominal file
    and the PI, then MPC and filter on the identified file; their folders.

    Raises
    ------
    IdentifyError
        A set of runs failed (run_experiments said why).
    """
    from .run_experiments import main as run_main
    passed = [t for t in args.overrides if not t.startswith("excitation.")]
    model_nodes = [MODEL_CONTROLLER] + [e.name for e in graph.estimators_for(MODEL_CONTROLLER)]
    on_identified = [f"{n}.bench_file={identified}" for n in model_nodes]
    sets = {"nominal": (f"{MODEL_CONTROLLER},{BASELINE}", passed),
            "identified": (MODEL_CONTROLLER, passed + on_identified)}
    folders = {}
    for name, (controllers, overrides) in sets.items():
        folder = args.results / name
        try:
            code = run_main(experiment_argv(args, folder, controllers, overrides), graph)
        except SystemExit as exc:
            raise IdentifyError(f"experiments on the {name} file: {exc}") from None
        if code != 0:
            raise IdentifyError(f"experiments on the {name} file failed (status {code}, see "
                                f"{folder}/report.md)")
        folders[name] = folder
    return folders


def rmse_table(folders: dict[str, Path]) -> dict:
    """``{profile: {label: [rmse per line, uL/s]}}`` from the results.json of
    the runs, labels 'MPC nominal file', 'MPC identified file', 'PI'; and
    the line names under the key ``None``."""
    rows: dict = {}
    labels = {("nominal", MODEL_CONTROLLER): "MPC nominal file",
              ("identified", MODEL_CONTROLLER): "MPC identified file",
              ("nominal", BASELINE): "PI"}
    for name, folder in folders.items():
        summary = json.loads((folder / "results.json").read_text())
        for run in summary["runs"]:
            label = labels.get((name, run["controller"]))
            if label is None or not run["analysis"]:
                continue
            lines = run["analysis"]["lines"]
            rows[None] = list(lines)
            rows.setdefault(run["profile"], {})[label] = [lines[n]["rmse_ul_s"] for n in lines]
    return rows


def table_text(rows: dict, plant_bench: Path) -> list[str]:
    """Table 1 with the controllers side by side, and who beats PI (rows in
    this order: nominal file, identified file, any other label, PI)."""
    names = rows.get(None, [])
    order = ["MPC nominal file", "MPC identified file"]
    order += sorted({lb for p, by in rows.items() if p is not None for lb in by}
                    - set(order) - {"PI"}) + ["PI"]
    out = [f"Table 1 on {plant_bench}: RMSE of the true flows against the setpoints, uL/s",
           f"{'Reference':18s}{'controller':22s}" + "".join(f"{'RMSE ' + n:>14s}" for n in names),
           "-" * (40 + 14 * len(names))]
    better = {label: 0 for label in order[:-1]}
    cells = 0
    for profile, by_label in rows.items():
        if profile is None:
            continue
        for i, label in enumerate(l for l in order if l in by_label):
            out.append(f"{profile if i == 0 else '':18s}{label:22s}"
                       + "".join(f"{v:14.3f}" for v in by_label[label]))
        pi = by_label.get("PI")
        if pi is not None:
            cells += len(pi)
            for label in better:
                better[label] += sum(a < b for a, b in zip(by_label.get(label, []), pi))
    out += [f"{label} below PI in {n} of {cells} cells" for label, n in better.items()]
    return out


def _prepare(args, graph: Graph):
    """Check everything before anything starts; returns (composition,
    specs, schedule duration).  IdentifyError with the reason otherwise."""
    import datetime as _dt

    from microflu_plant.bench import BenchError, load_bench
    nominal = config_file(args.config_dir, "microflu_plant", "bench.yaml")
    args.plant_bench = Path(args.plant_bench or nominal).resolve()
    try:
        bench, rig = load_bench(nominal), load_bench(args.plant_bench)
    except (BenchError, OSError) as exc:
        raise IdentifyError(str(exc)) from None
    if rig.line_names != bench.line_names:
        raise IdentifyError(f"--plant-bench lines {rig.line_names} differ from the nominal "
                            f"bench's {bench.line_names}")
    overrides = split_overrides(args.overrides)
    try:
        domain, why = choose_domain_id(args.domain_id)
    except ValueError as exc:
        raise IdentifyError(str(exc)) from None
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    print(f"ROS domain {domain} ({why})", flush=True)
    comp = graph.identification("sim")
    files = {e.name: config_file(args.config_dir, e.package, e.params_file)
             for e in comp.nodes if e.params_file}
    (exc,) = comp.role("excitation")
    try:
        duration, period = excitation_duration_s(files[exc.name], bench,
                                                 overrides.get(exc.name, {}))
    except ValueError as err:
        raise IdentifyError(f"excitation: {err}") from None
    rate = overrides.get("plant", {}).get("sensor_rate_hz", 10.0)
    if abs(period * float(rate) - 1.0) > 1e-9:
        raise IdentifyError(f"excitation.sample_time_s ({period:g} s) must be the plant's "
                            f"sensor period (1 / {rate} Hz)")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    args.results = Path(args.results or Path("results") / f"identify-{stamp}").resolve()
    if (args.results / "identification").exists():
        raise IdentifyError(f"{args.results} holds an identification already; choose a new "
                            "--results folder")
    specs = identification_specs(
        comp, bag=args.results / "identification" / "bag", nominal=nominal,
        plant_bench=args.plant_bench, duration_s=duration, seed=args.seed,
        params_file=lambda e: files.get(e.name), overrides=overrides)
    return comp, specs, duration, nominal


def main(argv=None, graph: Graph = GRAPH) -> int:
    """The command (see the module docstring): 0 when every step worked, 2
    when the fit refuses the data (one line, no bench file), 1 otherwise."""
    from .identification import IdentificationError
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    t0 = time.monotonic()
    try:
        comp, specs, duration, nominal = _prepare(args, graph)
        print(f"identify: excitation {duration:g} s simulated on {args.plant_bench} -> "
              f"{args.results}", flush=True)
        wall = run_excitation(comp, specs, args.results / "identification" / "logs", duration)
        print(f"identify: excitation done in {wall:.1f} s wall "
              f"({duration / wall:.1f}x real time)", flush=True)
        identified = fit_bench(specs["recorder"].parameters["bag_path"], nominal, args.results)
        if not args.no_experiments:
            folders = run_paper_experiments(args, identified, graph)
            text = table_text(rmse_table(folders), args.plant_bench)
            (args.results / "table1.txt").write_text("\n".join(text) + "\n")
            print("\n".join(text), flush=True)
    except IdentificationError as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    except IdentifyError as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 1
    print(f"identify: done in {time.monotonic() - t0:.1f} s wall; results in {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
