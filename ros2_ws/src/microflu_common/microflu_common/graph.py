"""
The node graph of microflu, written once: which nodes exist, what starts
them, which topics link them, and how they are put together.

Every node of the product is one :class:`NodeEntry` of :data:`GRAPH`: its
default name (also the name of its params file ``config/<name>.yaml`` and of
its start script ``scripts/<name>.sh``), package and executable (what
``ros2 run`` starts), params file, the import path of its parameter table,
its role and the topics it subscribes and publishes (from
:mod:`microflu_common.topics`).  From those topics the graph derives what a
composition needs: a controller that subscribes ``state_estimate`` gets the
estimator that publishes it, and the number of ``flow_rates`` listeners the
plant waits for is the number of nodes that subscribe it.

Two compositions, each with its start and stop order by role:

* ``sim`` (:meth:`Graph.sim`, the experiment runner): recorder first (so that
  the controllers' first parameter declarations are in the bag), then the
  estimator, the controller and the reference player; the plant last, once
  the loop listens, because it is the clock.  Stop: reference, controller,
  estimator (nothing more is asked of the plant), plant, recorder last (the
  bag holds the shutdown).
* ``hardware`` (:meth:`Graph.hardware`, ``scripts/hardware_graph.sh``): the
  driver first (it owns the instruments and holds the safe pressure until the
  first command; the others start once it logs its ready line), then
  estimator, controller, recorder.  Stop: the driver first (every pressure to
  the safe value), then controller, estimator, recorder last.
* ``identification`` (:meth:`Graph.identification`, ``scripts/identify.sh``
  and its rig path): the measurement source (plant in ``sim``, driver on the
  ``hardware``), the recorder and the open-loop excitation that takes the
  controller's place.  Sim: recorder, excitation, plant last (the clock);
  hardware: driver, recorder, excitation (it commands once everything
  records).  The excitation exits by itself once its schedule is played;
  stop: excitation, source, recorder.

Adding a controller is one entry (role ``controller``) besides its module and
entry point; a test or a study adds entries without editing this file with
:meth:`Graph.with_nodes` (a :class:`NodeEntry` may name a Python ``module``
started with ``python -m`` instead of an installed executable).

No rclpy here.  ``python -m microflu_common.graph --help`` prints the graph
for shell scripts.

Examples
--------
>>> from microflu_common.graph import GRAPH
>>> GRAPH.sim("mpc").start_order
('recorder', 'kalman', 'mpc', 'reference', 'plant')
>>> GRAPH.sim("pi").listeners("flow_rates")
2
>>> GRAPH.needs_filter("mpc"), GRAPH.needs_filter("pi")
(True, False)

"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from .topics import (CLOCK, DIAGNOSTICS, FLOW_ESTIMATE, FLOW_RATES, FLOW_SETPOINTS,
                     JOINT_TOPICS, PARAMETER_EVENTS, PLANT_STATE, PRESSURE_COMMANDS,
                     REFERENCE_ACK, REGULATOR_MODEL, SETPOINT_PREVIEW, STATE_ESTIMATE,
                     TOPICS)

#: what a node is for; a composition picks nodes by role
ROLES = ("plant", "driver", "estimator", "controller", "reference", "recorder", "replay",
         "excitation", "viewer")
#: topic names an entry may list: the contract's and the parameter events
KNOWN_TOPICS = tuple(t.name for t in TOPICS) + (PARAMETER_EVENTS,)

#: start and stop order of each composition, by role (see the module docstring)
SIM_START = ("recorder", "estimator", "controller", "reference", "plant")
SIM_STOP = ("reference", "controller", "estimator", "plant", "recorder")
HARDWARE_START = ("driver", "estimator", "controller", "recorder")
HARDWARE_STOP = ("driver", "controller", "estimator", "recorder")
#: identification graphs (an excitation in the controller's place), by source kind
IDENT_START = {"sim": ("recorder", "excitation", "plant"),
               "hardware": ("driver", "recorder", "excitation")}
IDENT_STOP = {"sim": ("excitation", "plant", "recorder"),
              "hardware": ("excitation", "driver", "recorder")}
#: the role of each composition's measurement source
SOURCE_ROLE = {"sim": "plant", "hardware": "driver"}

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TABLE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


@dataclass(frozen=True)
class NodeEntry:
    """
    One node of the graph.

    Parameters
    ----------
    name : str
        Default node name; also ``<name>.yaml`` (params) and ``<name>.sh``.
    role : str
        One of :data:`ROLES`.
    package : str or None
        ROS package that installs ``executable`` (and holds the params file).
    executable : str or None
        What ``ros2 run <package> <executable>`` starts.
    params_file : str or None
        File name of the node's params file in the config folder.
    table : str or None
        Import path ``module:ATTRIBUTE`` of the node's ``ParamTable``.
    subscribes, publishes : tuple of str
        Topic names (:mod:`microflu_common.topics`).
    module : str or None
        Instead of ``executable``: a Python module started as
        ``python -m <module>`` (tests, studies; never both).
    ready_line : str
        Text the node logs once it is up; a start script waits for it before
        it starts the next node ('' = do not wait).
    description : str
        One line for people.

    Raises
    ------
    ValueError
        A field out of its expected set; the message names the field.

    """

    name: str
    role: str
    package: str | None
    executable: str | None
    params_file: str | None
    table: str | None
    subscribes: tuple[str, ...] = ()
    publishes: tuple[str, ...] = ()
    module: str | None = None
    ready_line: str = ""
    description: str = ""

    def __post_init__(self):
        if not _NAME.match(self.name or ""):
            raise ValueError(f"node name '{self.name}': expected a ROS node name "
                             "(letters, digits, underscores; not starting with a digit)")
        if self.role not in ROLES:
            raise ValueError(f"node '{self.name}': role '{self.role}', expected one of {ROLES}")
        if (self.executable is None) == (self.module is None):
            raise ValueError(f"node '{self.name}': give exactly one of executable "
                             f"(with package) and module")
        if self.executable is not None and not self.package:
            raise ValueError(f"node '{self.name}': executable '{self.executable}' needs "
                             "its package")
        if self.table is not None and not _TABLE.match(self.table):
            raise ValueError(f"node '{self.name}': table '{self.table}', expected "
                             "'package.module:ATTRIBUTE'")
        object.__setattr__(self, "subscribes", tuple(self.subscribes))
        object.__setattr__(self, "publishes", tuple(self.publishes))
        unknown = [t for t in self.subscribes + self.publishes if t not in KNOWN_TOPICS]
        if unknown:
            raise ValueError(f"node '{self.name}': unknown topics {unknown}, expected "
                             f"names of {list(KNOWN_TOPICS)}")

    def load_table(self):
        """
        Import and return the node's ``ParamTable``.

        Raises
        ------
        LookupError
            The entry has no table, or its module or attribute is missing.

        """
        if self.table is None:
            raise LookupError(f"node '{self.name}' has no parameter table")
        module, attribute = self.table.split(":")
        try:
            return getattr(importlib.import_module(module), attribute)
        except (ImportError, AttributeError) as exc:
            raise LookupError(f"node '{self.name}': parameter table {self.table} is not "
                              f"importable ({exc})") from None


@dataclass(frozen=True)
class Composition:
    """Nodes of one graph in start order, and the order to stop them."""

    kind: str
    nodes: tuple[NodeEntry, ...]
    stop_order: tuple[str, ...]
    controller: str

    @property
    def start_order(self) -> tuple[str, ...]:
        return tuple(n.name for n in self.nodes)

    def node(self, name: str) -> NodeEntry:
        """
        The entry called ``name``.

        Raises
        ------
        KeyError
            Not in the composition; the message lists its nodes.

        """
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(f"node '{name}' is not in the {self.kind} graph {self.start_order}")

    def role(self, role: str) -> tuple[NodeEntry, ...]:
        return tuple(n for n in self.nodes if n.role == role)

    def listeners(self, topic: str, *, exclude_roles: Iterable[str] = ()) -> int:
        """How many nodes of the composition subscribe ``topic``."""
        skip = set(exclude_roles)
        return sum(1 for n in self.nodes if topic in n.subscribes and n.role not in skip)

    def published(self, roles: Iterable[str]) -> tuple[str, ...]:
        """Topics published by the nodes of ``roles``, in start order, once each."""
        wanted = set(roles)
        return tuple(dict.fromkeys(t for n in self.nodes if n.role in wanted
                                   for t in n.publishes))


@dataclass(frozen=True)
class Graph:
    """
    Every node of the product (:data:`GRAPH`), or those plus extra entries.

    Raises
    ------
    ValueError
        Two entries share a name.

    """

    entries: tuple[NodeEntry, ...]
    _by_name: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "entries", tuple(self.entries))
        names = [e.name for e in self.entries]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"node names must be unique, {twice} appear more than once")
        object.__setattr__(self, "_by_name", {e.name: e for e in self.entries})

    def with_nodes(self, *entries: NodeEntry) -> "Graph":
        """This graph plus ``entries`` (e.g. a controller under test)."""
        return Graph(self.entries + tuple(entries))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def node(self, name: str) -> NodeEntry:
        """
        The entry called ``name``.

        Raises
        ------
        KeyError
            Unknown name; the message lists the graph's nodes.

        """
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"unknown node '{name}', the graph has {list(self.names)}") from None

    def role(self, role: str) -> tuple[NodeEntry, ...]:
        return tuple(e for e in self.entries if e.role == role)

    def controllers(self) -> tuple[str, ...]:
        """Names of the controllers, in the graph's order."""
        return tuple(e.name for e in self.role("controller"))

    def controller(self, name: str) -> NodeEntry:
        """
        The controller entry ``name``.

        Raises
        ------
        KeyError
            Not a controller; the message lists the controllers.

        """
        entry = self._by_name.get(name)
        if entry is None or entry.role != "controller":
            raise KeyError(f"unknown controller '{name}', expected one of "
                           f"{list(self.controllers())}")
        return entry

    def estimators_for(self, controller: str) -> tuple[NodeEntry, ...]:
        """
        The estimators that publish what ``controller`` subscribes.

        Raises
        ------
        ValueError
            Two estimators publish the same input (the graph is ambiguous).

        """
        inputs = self.controller(controller).subscribes
        out = []
        for topic in inputs:
            found = [e for e in self.role("estimator") if topic in e.publishes]
            if len(found) > 1:
                raise ValueError(f"controller '{controller}': {topic} is published by several "
                                 f"estimators {[e.name for e in found]}")
            out += [e for e in found if e not in out]
        return tuple(out)

    def needs_filter(self, controller: str) -> bool:
        """Whether ``controller`` runs on an estimator's output (mpc: yes)."""
        return bool(self.estimators_for(controller))

    def sim(self, controller: str, *, recorder: bool = True,
            reference: bool = True) -> Composition:
        """The simulated graph of ``controller`` (see the module docstring)."""
        roles = {"controller", "estimator", "plant"}
        roles |= {"recorder"} if recorder else set()
        roles |= {"reference"} if reference else set()
        return self._compose("sim", controller, roles, SIM_START, SIM_STOP)

    def hardware(self, controller: str = "mpc", *, recorder: bool = True) -> Composition:
        """The hardware graph of ``controller`` (see the module docstring)."""
        roles = {"controller", "estimator", "driver"} | ({"recorder"} if recorder else set())
        return self._compose("hardware", controller, roles, HARDWARE_START, HARDWARE_STOP)

    def identification(self, source: str = "sim") -> Composition:
        """
        The identification graph on ``source`` ('sim': the plant,
        'hardware': the driver): source, recorder and the excitation (see the
        module docstring); its ``controller`` is ''.

        Raises
        ------
        ValueError
            ``source`` is neither 'sim' nor 'hardware'.

        """
        if source not in IDENT_START:
            raise ValueError(f"identification source '{source}', expected one of "
                             f"{sorted(IDENT_START)}")
        roles = {SOURCE_ROLE[source], "recorder", "excitation"}
        return self._compose(f"identification ({source})", "", roles, IDENT_START[source],
                             IDENT_STOP[source])

    def _compose(self, kind: str, controller: str, roles: set, start: Sequence[str],
                 stop: Sequence[str]) -> Composition:
        chosen = {"controller": (self.controller(controller),),
                  "estimator": self.estimators_for(controller)} if controller else {}
        for role in roles - set(chosen):
            found = self.role(role)
            if len(found) != 1:
                raise ValueError(f"the {kind} graph needs one node of role '{role}', the "
                                 f"graph has {[e.name for e in found]}")
            chosen[role] = found
        nodes = tuple(e for r in start if r in roles for e in chosen[r])
        order = tuple(e.name for r in stop if r in roles for e in chosen[r])
        return Composition(kind, nodes, order, controller)


def _entries() -> tuple[NodeEntry, ...]:
    """The product's nodes."""
    loop = (PRESSURE_COMMANDS, FLOW_SETPOINTS, DIAGNOSTICS)
    return (
        NodeEntry("plant", "plant", "microflu_plant", "plant_node", "plant.yaml",
                  "microflu_plant.plant_params:TABLE",
                  subscribes=(PRESSURE_COMMANDS, REFERENCE_ACK),
                  publishes=(FLOW_RATES, PLANT_STATE, CLOCK, DIAGNOSTICS),
                  description="simulated bench (full nonlinear model), wall or sim clock"),
        NodeEntry("fluigent", "driver", "microflu_fluigent_driver", "fluigent_node",
                  "fluigent.yaml", "microflu_fluigent_driver.fluigent_params:TABLE",
                  subscribes=(PRESSURE_COMMANDS,), publishes=(FLOW_RATES, DIAGNOSTICS),
                  ready_line="Fluigent bench:",
                  description="Fluigent hardware driver with its safety envelope"),
        NodeEntry("kalman", "estimator", "microflu_estimator", "kalman_node", "kalman.yaml",
                  "microflu_estimator.kalman_params:TABLE",
                  subscribes=(FLOW_RATES, PRESSURE_COMMANDS),
                  publishes=(STATE_ESTIMATE, FLOW_ESTIMATE, DIAGNOSTICS),
                  description="Kalman filter on the simplified model"),
        NodeEntry("mpc", "controller", "microflu_mpc", "mpc_node", "mpc.yaml",
                  "microflu_mpc.mpc_params:TABLE",
                  subscribes=(STATE_ESTIMATE, FLOW_RATES, SETPOINT_PREVIEW),
                  publishes=loop, description="model predictive controller (DAQP or OSQP)"),
        NodeEntry("adaptive", "controller", "microflu_mpc", "adaptive_node", "adaptive.yaml",
                  "microflu_mpc.adaptive_params:TABLE",
                  subscribes=(STATE_ESTIMATE, FLOW_RATES), publishes=loop + (REGULATOR_MODEL,),
                  description="MPC with online identification of the regulator models"),
        NodeEntry("pi", "controller", "microflu_mpc", "pi_node", "pi.yaml",
                  "microflu_mpc.pi_params:TABLE", subscribes=(FLOW_RATES,), publishes=loop,
                  description="PI baseline, one loop per line on the measured flow"),
        NodeEntry("reference", "reference", "microflu_mpc", "reference_node",
                  "reference.yaml", "microflu_mpc.reference_params:TABLE",
                  subscribes=(FLOW_SETPOINTS,),
                  publishes=(REFERENCE_ACK, SETPOINT_PREVIEW, DIAGNOSTICS),
                  description="plays a setpoint profile into the controller"),
        NodeEntry("recorder", "recorder", "microflu_experiments", "recorder",
                  "recorder.yaml", "microflu_experiments.recorder_params:TABLE",
                  subscribes=JOINT_TOPICS + (SETPOINT_PREVIEW, DIAGNOSTICS, PARAMETER_EVENTS,
                                             CLOCK),
                  publishes=(DIAGNOSTICS,), description="MCAP bag of the contract's topics"),
        NodeEntry("excitation", "excitation", "microflu_experiments", "excitation",
                  "excitation.yaml", "microflu_experiments.excitation_params:TABLE",
                  subscribes=(FLOW_RATES,), publishes=(PRESSURE_COMMANDS, DIAGNOSTICS),
                  ready_line="excitation ready:",
                  description="open-loop identification experiment (steps, PRBS) on "
                              "pressure_commands"),
        NodeEntry("replay", "replay", "microflu_experiments", "replay", "replay.yaml",
                  "microflu_experiments.replay_params:TABLE",
                  publishes=JOINT_TOPICS + (DIAGNOSTICS, CLOCK),
                  description="republishes a bag with its original timing"),
        NodeEntry("live", "viewer", "microflu_experiments", "live", "live.yaml",
                  "microflu_experiments.live_params:TABLE",
                  subscribes=(FLOW_RATES, FLOW_SETPOINTS, PRESSURE_COMMANDS),
                  publishes=(DIAGNOSTICS,),
                  description="live view: flows vs setpoints, commands vs regulator "
                              "pressures"),
    )


#: the product's graph
GRAPH = Graph(_entries())


# ----------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m microflu_common.graph",
                                 description="The microflu node graph, for scripts.")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="every node: name role package executable params table")
    node = sub.add_parser("node", help="'package executable' of a node")
    node.add_argument("name")
    for command, text in (("start", "start order: 'name<TAB>role<TAB>ready line' per node"),
                          ("stop", "stop order: one name a line")):
        p = sub.add_parser(command, help=text)
        p.add_argument("kind", choices=("sim", "hardware", "identification"),
                       help="identification: the rig's (driver, recorder, excitation)")
        p.add_argument("--controller", default="mpc")
        p.add_argument("--no-recorder", action="store_true")
    return ap


def _composition(args, graph: Graph) -> Composition:
    if args.kind == "identification":
        return graph.identification("hardware")
    if args.kind == "sim":
        return graph.sim(args.controller, recorder=not args.no_recorder)
    return graph.hardware(args.controller, recorder=not args.no_recorder)


def main(argv: Sequence[str] | None = None, graph: Graph = GRAPH) -> int:
    """Print a query of the graph (see ``--help``); status 2 on a bad name."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            for e in graph.entries:
                print("\t".join(str(x) for x in (e.name, e.role, e.package, e.executable
                                                 or f"-m {e.module}", e.params_file, e.table)))
        elif args.command == "node":
            e = graph.node(args.name)
            print(f"{e.package}\t{e.executable}" if e.executable else f"-m\t{e.module}")
        elif args.command == "start":
            for e in _composition(args, graph).nodes:
                print(f"{e.name}\t{e.role}\t{e.ready_line}")
        else:
            print("\n".join(_composition(args, graph).stop_order))
    except (KeyError, ValueError) as exc:
        print(f"microflu_common.graph: {exc.args[0]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
