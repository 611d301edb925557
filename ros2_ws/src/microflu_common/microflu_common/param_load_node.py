"""
``ros2 run microflu_common param_load /mpc tuning.yaml``: an all-or-nothing
``ros2 param load`` (see :mod:`microflu_common.param_file` for why).

Exit status 0 when every parameter was set, 1 when nothing was (the reason on
stderr), 2 on a usage error.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.node import Node

from . import ros_edge as rc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="param_load", description=__doc__.split("\n\n")[0])
    ap.add_argument("node", help="fully qualified node name, e.g. /mpc or /bench_a/mpc")
    ap.add_argument("params_file", help="ROS params file (sections /** and/or the node)")
    ap.add_argument("--timeout", type=float, default=10.0, metavar="S",
                    help="seconds to wait for the node's parameter services (default 10)")
    words = sys.argv if argv is None else ["param_load", *argv]
    args = ap.parse_args(rclpy.utilities.remove_ros_args(words)[1:])
    target = args.node if args.node.startswith("/") else "/" + args.node
    rclpy.init(args=words)
    node = Node("param_load", start_parameter_services=False)
    try:
        n = rc.load_params_file(node, target, args.params_file, args.timeout)
    except ValueError as exc:
        print(f"param_load: {exc}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"param_load: set {n} parameters on {target} atomically")
    return 0


if __name__ == "__main__":
    sys.exit(main())
