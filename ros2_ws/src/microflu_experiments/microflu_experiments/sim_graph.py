"""One simulated experiment run as processes: which nodes (the graph's
``sim`` composition of a controller, :mod:`microflu_common.graph`), with
which parameters, and what "the loop is up" means before time starts.

Every node runs in simulated time (``use_sim_time``) on the nominal bench;
the plant publishes ``/clock`` in lockstep on the plant bench (the nominal
one, or a perturbed one for a robustness study).  The parameters depend on a
node's role, never on which controller it is:

* recorder: ``bag_path``, and the run's metadata as ``custom_data``
  (:mod:`.run_metadata`);
* estimator: ``command_wait_s`` = 1 s (in lockstep a measurement may overtake
  the command that produced it: the filter waits for it as long as it takes,
  and never waits when the command is in);
* controller: nothing more;
* reference: the profile, the controller's node name, ``lockstep``;
* plant: clock, lockstep, duration, seed, ``start_wait_s``, and what it waits
  for before time starts -- as many ``flow_rates`` and ``plant_state``
  listeners as the composition has, and the acknowledgement topics of the
  reference.

No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from microflu_common.graph import Composition, NodeEntry
from microflu_common.topics import FLOW_RATES, JOINT_TOPICS, PLANT_STATE

from .process_graph import NodeSpec
from .run_metadata import custom_data_entries

#: wall seconds the plant waits, once the loop and the recorder listen, before
#: time starts, so that the new subscriptions are matched
START_WAIT_S = 0.5
#: wall seconds the filter waits for the command of a measurement (lockstep)
ESTIMATOR_COMMAND_WAIT_S = 1.0


@dataclass(frozen=True)
class SimRun:
    """What one run is, besides its graph: bag, duration (simulated s), plant
    noise seed, bench files, the profile to play, and what the bag's
    ``custom_data`` says about it (:func:`.run_metadata.run_metadata`)."""

    bag: Path
    duration_s: float
    seed: int
    nominal_bench: Path
    plant_bench: Path
    profile_file: Path
    profile_name: str
    metadata: dict = field(default_factory=dict, compare=False)


def role_parameters(entry: NodeEntry, comp: Composition, run: SimRun) -> dict:
    """The parameters ``entry`` gets in ``run`` (see the module docstring),
    in the order they go on its command line.

    Raises
    ------
    ValueError
        A role that has no place in a simulated run.
    """
    sim = {"use_sim_time": True}
    bench = {"bench_file": str(run.nominal_bench)}
    if entry.role == "recorder":
        meta = {"custom_data": custom_data_entries(run.metadata)} if run.metadata else {}
        return {"bag_path": str(run.bag), **meta, **sim}
    if entry.role == "estimator":
        return {**bench, "command_wait_s": ESTIMATOR_COMMAND_WAIT_S, **sim}
    if entry.role == "controller":
        return {**bench, **sim}
    if entry.role == "reference":
        return {"profile_file": str(run.profile_file), "profile_name": run.profile_name,
                "controller_node": f"/{comp.controller}", "lockstep": True, **bench, **sim}
    if entry.role == "plant":
        return {"bench_file": str(run.plant_bench), "clock_mode": "sim", "lockstep": True,
                "sim_duration_s": float(run.duration_s), "seed": run.seed,
                "start_wait_s": START_WAIT_S,
                "min_listeners": comp.listeners(FLOW_RATES),
                "min_state_listeners": comp.listeners(PLANT_STATE),
                "lockstep_ack_topics": [t for t in comp.published(("reference",))
                                        if t in entry.subscribes]}
    raise ValueError(f"node '{entry.name}': role '{entry.role}' has no place in a simulated "
                     "run (expected recorder, estimator, controller, reference or plant)")


def node_specs(comp: Composition, run: SimRun,
               params_file: Callable[[NodeEntry], Path | None],
               overrides: dict | None = None) -> dict[str, NodeSpec]:
    """The process of every node of ``comp``, in start order: its params file
    (``params_file(entry)``), its role's parameters, then the ``overrides``
    given for its name (``{node: {param: value}}``), which win."""
    specs = {}
    for entry in comp.nodes:
        params = role_parameters(entry, comp, run)
        params.update((overrides or {}).get(entry.name, {}))
        specs[entry.name] = NodeSpec.of(entry, params_file(entry), params)
    return specs


def loop_listeners(comp: Composition) -> int:
    """``flow_rates`` listeners of the loop (the recorder aside, which
    subscribes once it sees the plant's publisher)."""
    return comp.listeners(FLOW_RATES, exclude_roles=("recorder",))


def recorded_first(comp: Composition) -> list[str]:
    """The loop's JointState topics (absolute names) published by the nodes
    that start before the plant: the recorder must subscribe to them before
    time starts, so that the bag holds them from their first message."""
    (recorder,) = comp.role("recorder")
    published = comp.published(("estimator", "controller", "reference"))
    return ["/" + t for t in published if t in JOINT_TOPICS and t in recorder.subscribes]
