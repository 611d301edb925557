"""Start and stop a graph of microflu nodes as separate processes, the way a
lab engineer does from shell scripts: each node is the executable that
``ros2 run <package> <executable>`` would run, with its params file and
``-p name:=value`` overrides.  This is THE start/stop code: the experiment
runner, the benchmarks, the test harness (``tests/ros_harness.py``) and
``scripts/run_node.sh`` (through ``python -m
microflu_experiments.process_graph command ...``) all start processes here.
What to start comes from :mod:`microflu_common.graph`.  No rclpy here: this
is process plumbing.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from microflu_common.graph import GRAPH, NodeEntry


def installed_executable(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` of the installed workspace:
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
    """The command line that starts ``executable`` of ``package``.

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
    """Render a parameter value for ``-p name:=value``.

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
        return "[" + ", ".join(format_parameter(v) for v in value) + "]"
    return str(value)


def parse_override(text: str) -> tuple[str, str, object]:
    """``node.param=value`` -> (node, param, typed value).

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


@dataclass
class NodeSpec:
    """One node process: what to start, under which name, with which
    parameters (``params_file`` first, then ``parameters`` as ``-p``, in
    order).  ``module`` (a Python module run with ``python -m``) takes the
    place of ``package``/``executable`` when set."""

    package: str | None
    executable: str | None
    name: str
    params_file: Path | None = None
    parameters: dict = field(default_factory=dict)
    module: str | None = None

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
        cmd = self.base_command() + ["--ros-args"]
        if self.params_file is not None:
            cmd += ["--params-file", str(self.params_file)]
        for key, value in self.parameters.items():
            cmd += ["-p", f"{key}:={format_parameter(value)}"]
        return cmd


def spawn(cmd: list[str], log: Path | None = None, env: dict | None = None, *,
          header: bool = False) -> subprocess.Popen:
    """Start ``cmd`` in a session of its own (so a signal reaches its whole
    process group), output to ``log`` (``None``: discarded); ``header``
    writes the command line as the log's first line."""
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
    """Send ``sig`` to the process group of ``proc`` and wait; SIGKILL it if it
    has not exited after ``timeout_s``.  Returns the exit code (``-9`` when
    killed)."""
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
    """The processes of one run; stops them all whatever happens."""

    def __init__(self, log_dir: Path, env: dict | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ if env is None else env)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        """Start ``spec``; its output goes to ``<log_dir>/<name>.log``, after
        the command line."""
        proc = spawn(spec.command(), self.log_dir / f"{spec.name}.log", self.env, header=True)
        self.procs[spec.name] = proc
        return proc

    def failed(self) -> dict[str, int]:
        """Processes that have already exited, with their return codes."""
        return {name: p.returncode for name, p in self.procs.items() if p.poll() is not None}

    def stop(self, names: list[str] | None = None, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT the named processes (all by default) in that order, waiting
        for each; SIGKILL what does not stop in ``timeout_s``."""
        codes = {}
        for name in names if names is not None else list(self.procs):
            proc = self.procs.get(name)
            if proc is not None:
                codes[name] = stop_process(proc, signal.SIGINT, timeout_s)
        return codes

    def close(self) -> None:
        self.stop()

    def log_tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        try:
            return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def wait_until(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def resolve_command(words: list[str]) -> tuple[int, list[str]]:
    """What ``scripts/run_node.sh`` starts for its first words: a node of the
    graph (``mpc``: one word used) or ``PACKAGE EXECUTABLE`` (two words).
    Returns (words used, command line).

    Raises
    ------
    ValueError
        Neither a node of the graph nor a package and an executable.
    RuntimeError
        The executable is not installed.
    """
    words = [w for w in words if w]
    if words and words[0] in GRAPH.names:
        return 1, NodeSpec.of(GRAPH.node(words[0])).base_command()
    if len(words) < 2 or words[1].startswith("-"):
        raise ValueError(f"expected a node of the graph {list(GRAPH.names)} or a package "
                         f"and an executable, got {words}")
    return 2, executable_command(words[0], words[1])


def main(argv=None) -> int:
    """``command WORD [WORD]``: print how many words name the node, then its
    command line, one word a line (``scripts/run_node.sh`` execs it)."""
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
