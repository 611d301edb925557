"""
``host_node``: a long-lived process that runs graph nodes one after the
other, each exactly as its own process would (its ``main()`` on its command
line), so that a series of experiments pays Python's and rclpy's start-up
once per node instead of once per run.

    python -m microflu_experiments.host_node --reply-fd FD [--preload MODULE ...]

The experiment runner starts one host per node of its graphs
(:class:`microflu_experiments.process_graph.HostPool`) and talks to it over
two pipes:

* **stdin**, one JSON object a line: ``{"main": "pkg.module:main", "argv":
  [program, "--ros-args", ...], "log": "/path/node.log", "header": "$ cmd"}``
  runs ``main()`` with ``sys.argv = argv`` -- a fresh rclpy context and a
  fresh node, nothing carried over from the previous run -- with file
  descriptors 1 and 2 on ``log`` (after the ``header`` line);
* the **reply pipe** (``--reply-fd``): ``ready`` once the preloaded modules
  are imported, then ``exited <code>`` when ``main()`` returned (its
  ``SystemExit`` code; 1 with the traceback in the log if it raised).

A run is stopped as a node process is: SIGINT to the host, which reaches
rclpy's handler inside ``main()``.  Between runs SIGINT is ignored; SIGTERM
or the end of stdin ends the host.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import os
import signal
import sys
import traceback

import rclpy
import rclpy.utilities


def _load(target: str):
    """``'pkg.module:function'`` -> the function."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name or "main")


def _forget_run(context) -> None:
    """
    What a process exit would end: rclpy keeps the global executor of
    ``rclpy.spin`` (which ``run_node`` uses) bound to the run's context (a
    later run would spin a shut down executor and return at once), and a
    shut down context keeps its DDS participant, whose last node list the
    other participants would go on seeing.  Both go; the next run gets new ones.
    """
    setattr(rclpy, "__executor", None)
    context.destroy()
    gc.collect()


def run_one(request: dict) -> int:
    """
    Run one node's ``main()`` as described by ``request`` (see the module
    docstring); returns its exit code.
    """
    main = _load(request["main"])
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(request["log"], "w") as log:
        if request.get("header"):
            log.write(request["header"] + "\n")
            log.flush()
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
    code = 0
    sys.argv = list(request["argv"])
    context = rclpy.utilities.get_default_context()     # the one the run's init uses
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        result = main()
        code = result if isinstance(result, int) else 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        code = -signal.SIGINT      # stopped before rclpy's handler was in place
    except Exception:  # noqa: BLE001 - a node that crashes: its traceback, like a process
        traceback.print_exc()
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _forget_run(context)
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
    return code


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="host_node", description=__doc__.split("\n\n")[0])
    ap.add_argument("--reply-fd", type=int, required=True)
    ap.add_argument("--preload", action="append", default=[],
                    help="module to import before 'ready' (the node's)")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    reply = os.fdopen(args.reply_fd, "w", buffering=1)
    for module in args.preload:
        importlib.import_module(module)
    reply.write("ready\n")
    for line in sys.stdin:
        if not line.strip():
            continue
        code = run_one(json.loads(line))
        reply.write(f"exited {code}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
