"""
Start and stop a graph of microflu nodes as separate processes, the way a
lab engineer does from shell scripts: each node is the executable that
``ros2 run <package> <executable>`` would run, with its params file and
``-p name:=value`` overrides.  This is THE start/stop code: the experiment
runner, the benchmarks, the test harness (``tests/ros_harness.py``) and
``scripts/run_node.sh`` (through ``python -m
microflu_experiments.process_graph command ...``) all start processes here.
What to start comes from :mod:`microflu_common.graph`.  No rclpy here: this
is process plumbing.

**A graph under a namespace** (two benches side by side on one domain):
export ``MICROFLU_NAMESPACE=/bench_a`` (or set :attr:`NodeSpec.namespace`)
and every node this module starts -- the start scripts through
``run_node.sh`` included -- gets ``-r __ns:=/bench_a -r
/clock:=/bench_a/clock`` (:func:`namespace_remaps`): its relative topics and
services move under the namespace, and so does simulated time, which the
plant then publishes on ``/bench_a/clock`` and the nodes with
``use_sim_time`` follow.  Without the ``/clock`` remap two simulated benches
would both drive every node's clock.  ``/diagnostics``, ``/rosout`` and
``/parameter_events`` stay global, as in any ROS graph (statuses and log
lines carry the node's full name).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from microflu_common.domains import free_domain_id
from microflu_common.graph import GRAPH, NodeEntry


#: ROS domains a simulated experiment picks from when none is given (the
#: range every RMW maps to free ports on one host)
PRIVATE_DOMAINS = range(1, 102)


def choose_domain_id(requested: int | None, env=os.environ) -> tuple[int, str]:
    """
    The ROS domain for a simulated experiment and why.

    ``requested`` (``--domain-id``) wins; then an inherited ``ROS_DOMAIN_ID``;
    else one that no process on this host uses
    (:func:`microflu_common.domains.free_domain_id`, tried from an offset
    derived from this process id), so that two experiments started on one
    machine (or a lab's other graphs on domain 0) do not answer each other's
    nodes.

    Raises
    ------
    ValueError
        ``requested`` or the inherited value outside 0..232.

    """
    if requested is not None:
        if not 0 <= requested <= 232:
            raise ValueError(f"--domain-id must be 0..232, got {requested}")
        value, why = requested, "--domain-id"
    elif env.get("ROS_DOMAIN_ID", "").strip():
        text = env["ROS_DOMAIN_ID"].strip()
        if not text.isdigit():
            raise ValueError(f"ROS_DOMAIN_ID must be an integer 0..232, got '{text}'")
        value, why = int(text), "ROS_DOMAIN_ID"
    else:
        value = free_domain_id(PRIVATE_DOMAINS, os.getpid())
        why = "private to this run: set ROS_DOMAIN_ID or --domain-id to watch it"
    if not 0 <= value <= 232:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer 0..232, got {value}")
    return value, why


def installed_executable(package: str, executable: str) -> Path:
    """
    ``<prefix>/lib/<package>/<executable>`` of the installed workspace:
    what ``ros2 run`` execs.

    Raises
    ------
    RuntimeError
        The package is not installed or the executable is missing.

    """
    try:
        from ament_index_python.packages import get_package_prefix
        prefix = Path(get_package_prefix(package))
    except Exception as exc:  # noqa: BLE001 - PackageNotFoundError or a broken index
        raise RuntimeError(f"package '{package}' is not installed ({exc}); build the "
                           "workspace (scripts/setup.sh) and source it") from None
    path = prefix / "lib" / package / executable
    if not os.access(path, os.X_OK):
        raise RuntimeError(f"{path} is missing or not executable: rebuild the workspace "
                           "(scripts/setup.sh)")
    return path


def executable_command(package: str, executable: str) -> list[str]:
    """
    The command line that starts ``executable`` of ``package``.

    ``ros2 run`` when the ROS 2 CLI is on PATH; otherwise the installed
    ``<prefix>/lib/<package>/<executable>``, which is what ``ros2 run`` execs.
    """
    if shutil.which("ros2"):
        return ["ros2", "run", package, executable]
    return [str(installed_executable(package, executable))]


def module_command(module: str) -> list[str]:
    """The command line that runs a Python ``module`` as a node (``python -m``)."""
    return [sys.executable, "-m", module]


def format_parameter(value) -> str:
    """
    Render a parameter value for ``-p name:=value``.

    Floats get a dot and a signed exponent (``1.0e-07``) so that no YAML 1.1
    reader takes them for strings; lists are YAML flow sequences.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == 0 or (1e-3 <= abs(value) < 1e6):
            text = repr(value)
            return text if ("." in text or "e" in text or "inf" in text) else text + ".0"
        mantissa, exponent = f"{value:.12e}".split("e")
        mantissa = mantissa.rstrip("0")
        mantissa = mantissa + "0" if mantissa.endswith(".") else mantissa
        return f"{mantissa}e{int(exponent):+03d}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_list_item(v) for v in value) + "]"
    return str(value)


def _list_item(value) -> str:
    """
    An item of a flow sequence: a string that YAML would not read back as
    itself there (commas, brackets, ': ', quotes, 'true', '1') is double-quoted,
    and so is any string with a ':' -- PyYAML reads ``[a:b]`` back, but the
    libyaml inside rcl refuses a colon in a plain scalar of a flow sequence
    ("Couldn't parse parameter override rule"; a pytest command line with
    ``-p no:randomly`` in a bag's ``custom_data`` stopped the recorder).
    """
    text = format_parameter(value)
    if isinstance(value, str):
        try:
            plain = ":" not in text and yaml.safe_load(f"[{text}]") == [value]
        except yaml.YAMLError:
            plain = False
        if not plain:
            return json.dumps(value)
    return text


def parse_override(text: str) -> tuple[str, str, object]:
    """
    ``node.param=value`` -> (node, param, typed value).

    Raises
    ------
    ValueError
        If the text is not of that form.

    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ValueError(f"override '{text}' must look like node.parameter=value "
                         "(e.g. mpc.alpha=1.0e-6)")
    key, raw = text.split("=", 1)
    node, param = key.split(".", 1)
    if not node or not param:
        raise ValueError(f"override '{text}' must look like node.parameter=value")
    return node, param, _typed(raw.strip())


def _typed(raw: str):
    low = raw.lower()
    if low in ("true", "false"):
        return low == "true"
    if raw.startswith("[") and raw.endswith("]"):
        inner = raw[1:-1].strip()
        return [_typed(x.strip()) for x in inner.split(",")] if inner else []
    try:
        return int(raw)
    except ValueError:
        pass
    try:
        value = float(raw)
        if math.isfinite(value):
            return value
    except ValueError:
        pass
    return raw


#: the environment variable that puts the started nodes under a namespace
NAMESPACE_ENV = "MICROFLU_NAMESPACE"


def namespace_remaps(namespace: str) -> list[str]:
    """
    The ROS arguments that run a node under ``namespace`` with its own
    simulated clock (none for ``''``), as a ``--ros-args`` section (rcl
    reads a later ``--ros-args`` as the same section going on).

    Raises
    ------
    ValueError
        ``namespace`` is not an absolute ROS namespace.

    >>> namespace_remaps("/bench_a")
    ['--ros-args', '-r', '__ns:=/bench_a', '-r', '/clock:=/bench_a/clock']
    >>> namespace_remaps("")
    []

    """
    if not namespace:
        return []
    parts = namespace.split("/")
    if (parts[0] != "" or not all(parts[1:]) or not all(
            p.replace("_", "a").isalnum() and p.isascii() and not p[0].isdigit()
            for p in parts[1:])):
        raise ValueError(f"namespace '{namespace}' is not a ROS namespace: expected "
                         f"/name[/name...] (letters, digits, '_'; no digit first), "
                         f"e.g. /bench_a")
    return ["--ros-args", "-r", f"__ns:={namespace}", "-r", f"/clock:={namespace}/clock"]


def env_namespace(env=None) -> str:
    """The namespace :data:`NAMESPACE_ENV` asks for ('' if unset)."""
    return (os.environ if env is None else env).get(NAMESPACE_ENV, "").strip()


@dataclass
class NodeSpec:
    """
    One node process: what to start, under which name, with which
    parameters (``params_file`` first, then ``parameters`` as ``-p``, in
    order).  ``module`` (a Python module run with ``python -m``) takes the
    place of ``package``/``executable`` when set.  ``namespace`` (default:
    :data:`NAMESPACE_ENV`) runs it under a namespace with its own ``/clock``
    (:func:`namespace_remaps`).
    """

    package: str | None
    executable: str | None
    name: str
    params_file: Path | None = None
    parameters: dict = field(default_factory=dict)
    module: str | None = None
    namespace: str | None = None

    @classmethod
    def of(cls, entry: NodeEntry, params_file: Path | None = None,
           parameters: dict | None = None, *, name: str | None = None) -> "NodeSpec":
        """The process of a graph entry (``name`` only renames the log)."""
        return cls(entry.package, entry.executable, name or entry.name, params_file,
                   dict(parameters or {}), module=entry.module)

    def base_command(self) -> list[str]:
        """The command line without arguments."""
        if self.module is not None:
            return module_command(self.module)
        return executable_command(self.package, self.executable)

    def command(self) -> list[str]:
        ns = env_namespace() if self.namespace is None else self.namespace
        cmd = self.base_command() + namespace_remaps(ns) + ["--ros-args"]
        if self.params_file is not None:
            cmd += ["--params-file", str(self.params_file)]
        for key, value in self.parameters.items():
            cmd += ["-p", f"{key}:={format_parameter(value)}"]
        return cmd


def spawn(cmd: list[str], log: Path | None = None, env: dict | None = None, *,
          header: bool = False) -> subprocess.Popen:
    """
    Start ``cmd`` in a session of its own (so a signal reaches its whole
    process group), output to ``log`` (``None``: discarded); ``header``
    writes the command line as the log's first line.
    """
    out = subprocess.DEVNULL
    if log is not None:
        out = open(log, "w")
        if header:
            out.write("$ " + " ".join(cmd) + "\n")
            out.flush()
    try:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                env=dict(os.environ if env is None else env),
                                start_new_session=True)
    finally:
        if log is not None:
            out.close()      # the child has its own descriptor


def stop_process(proc: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 10.0) -> int:
    """
    Send ``sig`` to the process group of ``proc`` and wait; SIGKILL it if it
    has not exited after ``timeout_s``.  Returns the exit code (``-9`` when
    killed).
    """
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return -9
    return proc.returncode


class ProcessGraph:
    """
    The processes of one run; stops them all whatever happens.

    With ``hosts`` (a :class:`HostPool`), a node whose ``main()`` is known
    runs in the pool's long-lived process for it instead of a new process
    (same command line, same log, stopped by SIGINT the same way).
    """

    def __init__(self, log_dir: Path, env: dict | None = None,
                 hosts: "HostPool | None" = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ if env is None else env)
        self.hosts = hosts
        self.procs: dict = {}

    def start(self, spec: NodeSpec):
        """
        Start ``spec``; its output goes to ``<log_dir>/<name>.log``, after
        the command line.  Returns the process (or the hosted run, which
        answers ``poll``, ``wait``, ``pid`` and ``returncode`` alike).
        """
        log = self.log_dir / f"{spec.name}.log"
        if self.hosts is not None and self.hosts.can_host(spec):
            proc = self.hosts.run(spec, log)
        else:
            proc = spawn(spec.command(), log, self.env, header=True)
        self.procs[spec.name] = proc
        return proc

    def failed(self) -> dict[str, int]:
        """Processes that have already exited, with their return codes."""
        return {name: p.returncode for name, p in self.procs.items() if p.poll() is not None}

    def stop(self, names: list[str] | None = None, timeout_s: float = 10.0) -> dict[str, int]:
        """
        SIGINT the named processes (all by default) in that order, waiting
        for each; SIGKILL what does not stop in ``timeout_s``.
        """
        codes = {}
        for name in names if names is not None else list(self.procs):
            proc = self.procs.get(name)
            if proc is not None:
                codes[name] = stop_process(proc, signal.SIGINT, timeout_s)
        return codes

    def stop_together(self, names: list[str], timeout_s: float = 10.0) -> dict[str, int]:
        """
        SIGINT the named processes at once, then wait for each; SIGKILL
        what has not stopped ``timeout_s`` after the signal (for nodes whose
        order of stopping does not matter, e.g. a lockstep loop whose time is over).
        """
        running = {name: self.procs[name] for name in names if name in self.procs}
        for proc in running.values():
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        codes = {}
        for name, proc in running.items():
            try:
                codes[name] = proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                codes[name] = stop_process(proc, signal.SIGKILL, timeout_s)
        return codes

    def close(self) -> None:
        self.stop()

    def log_tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        try:
            return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def main_target(spec: NodeSpec) -> str | None:
    """
    ``'module:function'`` of the ``main()`` that ``spec``'s command runs
    (its console-script entry point, or ``<module>:main``), None if unknown.
    """
    if spec.module is not None:
        return f"{spec.module}:main"
    from importlib.metadata import entry_points
    dist = (spec.package or "").replace("_", "-")
    for ep in entry_points(group="console_scripts", name=spec.executable):
        if ep.dist is None or ep.dist.metadata["Name"].replace("_", "-") == dist:
            return ep.value.replace(" ", "")
    return None


class HostedRun:
    """
    One node's run inside a :class:`NodeHost`: ``poll``, ``wait``,
    ``returncode`` and ``pid`` (the host's, for signals) like a Popen.
    """

    def __init__(self, host: "NodeHost"):
        self.host = host
        self.pid = host.proc.pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self.host.exit_code(block_s=0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = self.host.exit_code(block_s=timeout)
        if self.returncode is None:
            raise subprocess.TimeoutExpired("host_node", timeout)
        return self.returncode


class NodeHost:
    """
    A ``host_node`` process (:mod:`microflu_experiments.host_node`) and
    its pipes: started with the node's module preloaded, then hands it one
    run after the other.
    """

    def __init__(self, preload: str, log: Path, env: dict):
        read_fd, write_fd = os.pipe()
        with open(log, "w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "microflu_experiments.host_node", "--reply-fd",
                 str(write_fd), "--preload", preload],
                stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, env=env,
                pass_fds=(write_fd,), start_new_session=True, text=True)
        os.close(write_fd)
        self._replies: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, args=(read_fd,), daemon=True)
        self._reader.start()
        self.ready = False

    def _read(self, fd: int) -> None:
        with os.fdopen(fd) as replies:
            for line in replies:
                self._replies.put(line.strip())
        self._replies.put("closed")

    def _next(self, block_s: float | None) -> str | None:
        try:
            return self._replies.get(timeout=block_s) if block_s != 0.0 else \
                self._replies.get_nowait()
        except queue.Empty:
            return None

    def alive(self) -> bool:
        return self.proc.poll() is None

    def run(self, spec: NodeSpec, log: Path, target: str) -> HostedRun:
        """Hand the host the run of ``spec`` (its ``main`` is ``target``)."""
        cmd, base = spec.command(), spec.base_command()
        # sys.argv as the program would see it: its path (python -m: the module) first
        request = {"main": target, "argv": [base[-1]] + cmd[len(base):], "log": str(log),
                   "header": "$ " + " ".join(cmd) + "   # in host_node " + str(self.proc.pid)}
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return HostedRun(self)

    def exit_code(self, block_s: float | None) -> int | None:
        """
        The code of the run in progress once it has exited, else None
        (waiting up to ``block_s``; None = for ever).
        """
        deadline = None if block_s is None else time.monotonic() + block_s
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            line = self._next(left)
            if line is None:
                return None
            if line == "ready":
                self.ready = True
            elif line.startswith("exited "):
                return int(line.split()[1])
            elif line == "closed":
                return self.proc.wait()

    def end_input(self) -> None:
        """Close the host's stdin: it exits once its current run is over."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def close(self, timeout_s: float = 10.0) -> None:
        """End the host (end of stdin); SIGKILL if it does not go."""
        try:
            self.end_input()
            self.proc.wait(timeout_s)
        except (OSError, subprocess.TimeoutExpired):
            stop_process(self.proc, signal.SIGKILL, timeout_s)


class HostPool:
    """
    One :class:`NodeHost` per node name, started on first use (or ahead,
    :meth:`prestart`) and reused by every later run of that node; a host that
    died (killed after a stop timeout) is replaced.

    Parameters
    ----------
    log_dir : Path
        The hosts' own output (``<name>.host.log``; a run's goes to its log).
    env : dict, optional

    """

    def __init__(self, log_dir: Path, env: dict | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ if env is None else env)
        self.hosts: dict[str, NodeHost] = {}

    def can_host(self, spec: NodeSpec) -> bool:
        return main_target(spec) is not None

    def host(self, spec: NodeSpec) -> NodeHost:
        host = self.hosts.get(spec.name)
        if host is None or not host.alive():
            module = main_target(spec).split(":")[0]
            host = NodeHost(module, self.log_dir / f"{spec.name}.host.log", self.env)
            self.hosts[spec.name] = host
        return host

    def prestart(self, specs) -> None:
        """Start the hosts of ``specs`` now (they import while other work goes on)."""
        for spec in specs:
            if self.can_host(spec):
                self.host(spec)

    def run(self, spec: NodeSpec, log: Path) -> HostedRun:
        return self.host(spec).run(spec, log, main_target(spec))

    def close(self) -> None:
        """
        End every host: all are told at once, then waited for (each
        takes a moment to tear down rclpy; one after the other they added
        up to seconds).
        """
        for host in self.hosts.values():
            host.end_input()
        for host in self.hosts.values():
            host.close()
        self.hosts.clear()


def wait_until(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def resolve_command(words: list[str]) -> tuple[int, list[str]]:
    """
    What ``scripts/run_node.sh`` starts for its first words: a node of the
    graph (``mpc``: one word used) or ``PACKAGE EXECUTABLE`` (two words).
    Returns (words used, command line; with :func:`namespace_remaps` when
    :data:`NAMESPACE_ENV` is set).

    Raises
    ------
    ValueError
        Neither a node of the graph nor a package and an executable.
    RuntimeError
        The executable is not installed.

    """
    words = [w for w in words if w]
    ns = namespace_remaps(env_namespace())
    if words and words[0] in GRAPH.names:
        return 1, NodeSpec.of(GRAPH.node(words[0])).base_command() + ns
    if len(words) < 2 or words[1].startswith("-"):
        raise ValueError(f"expected a node of the graph {list(GRAPH.names)} or a package "
                         f"and an executable, got {words}")
    return 2, executable_command(words[0], words[1]) + ns


def main(argv=None) -> int:
    """
    ``command WORD [WORD]``: print how many words name the node, then its
    command line, one word a line (``scripts/run_node.sh`` execs it).
    """
    ap = argparse.ArgumentParser(prog="python -m microflu_experiments.process_graph",
                                 description=main.__doc__.split(":")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    cmd = sub.add_parser("command", help="NODE, or PACKAGE EXECUTABLE (put -- before them)")
    cmd.add_argument("words", nargs="+")
    args = ap.parse_args(argv)
    try:
        used, line = resolve_command(args.words)
    except (ValueError, RuntimeError) as exc:
        print(f"run_node: {exc.args[0]}", file=sys.stderr)
        return 2
    print("\n".join([str(used)] + line))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
