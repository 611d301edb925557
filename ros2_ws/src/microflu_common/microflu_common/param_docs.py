"""
The documents derived from the parameter tables: the README's parameter
sections and the commented params files ``ros2_ws/src/<package>/config/<node>.yaml``.

    python -m microflu_common.param_docs --check   # exit 1 and say what drifted
    python -m microflu_common.param_docs --write   # regenerate both from the tables

The README holds one section per node between the markers
``<!-- BEGIN params:<node> -->`` and ``<!-- END params:<node> -->``; a params
file must be exactly what :meth:`ParamTable.yaml` writes for the values it
holds, so a renamed, misspelt or undocumented key, a stale comment or a value
the table refuses is caught (``tests`` run ``--check``).  Which tables and
files exist comes from the graph description (:mod:`microflu_common.graph`).

Config files have one home, their package's ``config/`` folder (installed to
``share/<package>/config``, found by the nodes through ``ament_index``); the
repository's top-level ``config/`` holds a relative symbolic link to each,
for the scripts and the users (``--check`` reports a missing or wrong link,
``--write`` makes it).  Without rclpy.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from .params import ParamTable


@dataclass(frozen=True)
class TableDoc:
    """One node's table and the file it documents."""

    node: str
    table: ParamTable
    params_file: str          # file name under config/, '' for none
    usage: str = ""           # how to start it, for the YAML header
    package: str = ""         # the package whose config/ holds the file


def load_table(path: str) -> ParamTable:
    """
    Import ``package.module:NAME`` and return the table.

    Raises
    ------
    ValueError
        The module or the name does not exist, or is not a ParamTable.

    """
    module_name, _, attr = path.partition(":")
    try:
        table = getattr(importlib.import_module(module_name), attr or "TABLE")
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"parameter table '{path}' cannot be loaded: {exc}") from None
    if not isinstance(table, ParamTable):
        raise ValueError(f"'{path}' is a {type(table).__name__}, not a ParamTable")
    return table


def yaml_header(doc: TableDoc) -> str:
    """The table's first doc line, how to start the node, then the rest of the doc."""
    title, _, rest = doc.table.doc.partition("\n")
    return "\n".join(t for t in (title, doc.usage, rest) if t)


def file_values(text: str, where: str) -> dict:
    """
    The ``/**: ros__parameters`` mapping of a params file's text.

    Raises
    ------
    ValueError
        Not that layout.

    """
    data = yaml.safe_load(text) or {}
    try:
        values = data["/**"]["ros__parameters"]
    except (KeyError, TypeError):
        raise ValueError(f"{where}: expected '/**: ros__parameters:' at the top") from None
    return dict(values or {})


def expected_yaml(doc: TableDoc, text: str, bench, where: str) -> str:
    """
    What the params file must read, given the values it holds.

    Raises
    ------
    ValueError
        A key the table does not know, or a value it refuses.

    """
    values = file_values(text, where)
    try:
        doc.table.check(values, bench.n_lines if bench is not None else None)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return doc.table.yaml(values, bench=bench, header=yaml_header(doc))


def readme_section(doc: TableDoc) -> str:
    return doc.table.markdown()


_MARK = re.compile(r"(<!-- BEGIN params:(?P<node>[\w-]+) -->\n)(?P<body>.*?)"
                   r"(<!-- END params:(?P=node) -->)", re.S)


def render_readme(text: str, docs: dict[str, TableDoc]) -> str:
    """
    ``text`` with every marked section replaced by its table.

    Raises
    ------
    ValueError
        A marker names a node without a table.

    """
    def repl(m):
        node = m.group("node")
        if node not in docs:
            raise ValueError(f"README marks params:{node}, but no node '{node}' has a table "
                             f"(known: {sorted(docs)})")
        return m.group(1) + readme_section(docs[node]) + "\n" + m.group(4)
    return _MARK.sub(repl, text)


def drift(root: Path, docs: dict[str, TableDoc], bench, write: bool = False) -> list[str]:
    """
    What differs between the tables and the files under ``root``; with
    ``write``, regenerate the files instead (and return what was rewritten).
    """
    out = []
    readme = root / "README.md"
    text = readme.read_text()
    missing = [n for n in docs if f"<!-- BEGIN params:{n} -->" not in text]
    out += [f"README.md: no section for {n} (<!-- BEGIN params:{n} --> ... END)"
            for n in missing]
    new = render_readme(text, docs)
    if new != text:
        out.append("README.md: parameter sections differ from the tables")
        if write:
            readme.write_text(new)
    for doc in docs.values():
        if not doc.params_file:
            continue
        path = package_config(root, doc.package, doc.params_file)
        where = str(path.relative_to(root))
        old = path.read_text() if path.exists() else "/**:\n  ros__parameters: {}\n"
        want = expected_yaml(doc, old, bench, where)
        if want != old:
            out.append(f"{where}: differs from the {doc.node} table")
            if write:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(want)
    return out + config_links(root, write)


def package_config(root: Path, package: str, filename: str) -> Path:
    """The one home of a config file: ``ros2_ws/src/<package>/config/<filename>``."""
    return root / "ros2_ws" / "src" / package / "config" / filename


def config_links(root: Path, write: bool = False) -> list[str]:
    """
    Problems with the top-level ``config/`` links (one per package config
    file, relative, nothing else but folders of data such as ``rigs/``); with
    ``write``, (re)make the links.
    """
    out = []
    top = root / "config"
    homes = {f.name: f for f in sorted((root / "ros2_ws" / "src").glob("*/config/*.yaml"))}
    for name, home in homes.items():
        link = top / name
        target = Path("..") / home.relative_to(root)
        if link.is_symlink() and Path(link.readlink()) == target:
            continue
        out.append(f"config/{name}: should be a link to {target}")
        if write:
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(target)
    for f in sorted(top.glob("*.yaml")):
        if f.name not in homes:
            out.append(f"config/{f.name}: no package holds it (put it in a package's config/)")
    return out


def table_docs(graph=None) -> dict[str, TableDoc]:
    """
    A :class:`TableDoc` for every node of the graph description that has a
    parameter table (the product's :data:`microflu_common.graph.GRAPH`).
    """
    if graph is None:
        from .graph import GRAPH as graph
    out = {}
    for e in graph.entries:
        if not e.table:
            continue
        usage = ""
        if e.executable and e.params_file:
            usage = (f"scripts/{e.name}.sh, or: ros2 run {e.package} {e.executable} "
                     f"--ros-args --params-file config/{e.params_file}")
        out[e.name] = TableDoc(e.name, load_table(e.table), e.params_file or "", usage,
                               e.package)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=Path.cwd(),
                    help="repository root (README.md, config/, ros2_ws/src)")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true")
    mode.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    try:    # the per-line defaults need a bench: run in the full workspace
        from microflu_plant.bench import load_bench
    except ImportError as exc:
        print(f"param_docs: needs microflu_plant for the bench file ({exc})", file=sys.stderr)
        return 1
    bench = load_bench(package_config(args.root, "microflu_plant", "bench.yaml"))
    try:
        problems = drift(args.root, table_docs(), bench, write=args.write)
    except ValueError as exc:
        print(f"param_docs: {exc}", file=sys.stderr)
        return 1
    for p in problems:
        print(("rewrote: " if args.write else "drift: ") + p)
    return 1 if problems and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
