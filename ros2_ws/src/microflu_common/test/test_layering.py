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
    for path in sorted(SRC.glob("microflu_*/microflu_*/**/*.py")):
        if not path.name.endswith(NODE_LAYER) and _imports_rclpy(path):
            offenders.append(str(path.relative_to(SRC)))
    assert offenders == [], f"rclpy imported outside the node layer: {offenders}"


#: a node file reads in one sitting, a function fits on a screen
NODE_FILE_MAX_LINES = 250
FUNCTION_MAX_LINES = 60


def _product_modules():
    yield from sorted(SRC.glob("microflu_*/microflu_*/**/*.py"))
    yield from sorted((SRC.parents[1] / "scripts").glob("*.py"))


def test_node_files_read_in_one_sitting():
    long = {str(p.relative_to(SRC.parents[1])): n for p in _product_modules()
            if p.name.endswith(NODE_LAYER) and p.name != "ros_edge.py"
            and (n := len(p.read_text().splitlines())) > NODE_FILE_MAX_LINES}
    assert long == {}, f"node files over {NODE_FILE_MAX_LINES} lines: {long}"


def test_functions_fit_on_a_screen():
    long = []
    for path in _product_modules():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > FUNCTION_MAX_LINES:
                    long.append(f"{path.relative_to(SRC.parents[1])}:{node.lineno} "
                                f"{node.name} ({n} lines)")
    assert long == [], f"functions over {FUNCTION_MAX_LINES} lines: {long}"
