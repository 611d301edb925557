"""Layering: only node modules and the one edge module import rclpy."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2]
#: modules that are ROS nodes (or the edge they share) and may import rclpy
NODE_LAYER = ("_node.py", "ros_edge.py", "replay.py")


def _imports_rclpy(path: Path) -> bool:
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "rclpy"
                                                 for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "rclpy":
            return True
    return False


def test_no_module_outside_the_node_layer_imports_rclpy():
    offenders = []
    for path in sorted(SRC.glob("microflu_*/microflu_*/*.py")):
        if not path.name.endswith(NODE_LAYER) and _imports_rclpy(path):
            offenders.append(str(path.relative_to(SRC)))
    assert offenders == [], f"rclpy imported outside the node layer: {offenders}"
