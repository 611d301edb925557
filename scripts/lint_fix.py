#!/usr/bin/env python3
"""Mechanical fixes for the ament lint tests (microflu_common.lint), one package at a time.

    python scripts/lint_fix.py ros2_ws/src/microflu_plant        # rewrite in place
    python scripts/lint_fix.py --check ros2_ws/src/microflu_plant  # list, change nothing

Only layout changes that cannot alter behaviour, the ones ament_pep257 asks for
wholesale in this code base:

* D213: a multi-line docstring's summary starts on the line after the quotes;
* D209: its closing quotes stand on a line of their own;
* D413: a blank line after the last numpy-style section (``Raises\\n------``);
* D204: one blank line after a class docstring;
* D301: the r prefix on a docstring with backslashes (TeX; ``\\\\`` becomes ``\\``).

The summaries themselves (D205, D400, D401, D415) and flake8's line lengths and
indents need a person.  Re-run after a merge: it is idempotent.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

_SECTION_RULE = re.compile(r"^\s*-{3,}\s*$")


def _docstrings(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                yield node, body[0].value


def _fixed_literal(literal: str, indent: str) -> str:
    m = re.match(r"^([rRuU]?)(\"\"\"|''')", literal)
    if not m or not literal.endswith(m.group(2)) or len(literal) < 6:
        return literal
    prefix, quote = m.group(1), m.group(2)
    body = literal[len(prefix) + 3:-3]
    if not prefix and "\\" in body:          # D301, with the same text
        if "\\\\" not in body:
            prefix = "r"                     # single backslashes: TeX, no escape meant
        elif "\\" not in body.replace("\\\\", ""):
            prefix, body = "r", body.replace("\\\\", "\\")   # escaped TeX: unescape
    if "\n" not in body:
        return prefix + quote + body + quote  # one line: at most D301
    if not body.startswith("\n"):
        body = "\n" + indent + body          # D213
    last = body.rsplit("\n", 1)[-1]
    if last.strip():
        body = body.rstrip() + "\n" + indent  # D209
    lines = body.split("\n")
    if any(_SECTION_RULE.match(ln) for ln in lines):
        content = body.rstrip()
        body = content + "\n\n" + indent      # D413: blank line after the last section
    return prefix + quote + body + quote


def fix_source(text: str) -> str:
    """``text`` with the docstring layout fixes applied."""
    tree = ast.parse(text)
    lines = text.splitlines(keepends=True)
    offsets = [0]
    for ln in lines:
        offsets.append(offsets[-1] + len(ln))
    edits = []
    for owner, const in _docstrings(tree):
        start = offsets[const.lineno - 1] + const.col_offset
        end = offsets[const.end_lineno - 1] + const.end_col_offset
        literal = text[start:end]
        line_start = text[offsets[const.lineno - 1]:start]
        indent = line_start if not line_start.strip() else " " * const.col_offset
        new = _fixed_literal(literal, indent)
        tail = ""
        if isinstance(owner, ast.ClassDef) and len(owner.body) > 1:
            after = text[end:].split("\n", 2)
            if len(after) > 1 and after[1].strip():
                tail = "\n"                  # D204
        if new != literal or tail:
            edits.append((start, end, new, tail))
    for start, end, new, tail in sorted(edits, reverse=True):
        rest = text[end:]
        if tail:
            nl = rest.index("\n") + 1
            rest = rest[:nl] + tail + rest[nl:]
        text = text[:start] + new + rest
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", type=Path, help="package folders or .py files")
    ap.add_argument("--check", action="store_true", help="list the files, change nothing")
    args = ap.parse_args(argv)
    changed = []
    for root in args.paths:
        files = [root] if root.suffix == ".py" else sorted(root.rglob("*.py"))
        for f in files:
            if any(part.startswith((".", "_")) for part in f.relative_to(root).parts[:-1]):
                continue
            old = f.read_text()
            new = fix_source(old)
            if new != old:
                ast.parse(new)                   # never write a file that does not parse
                changed.append(f)
                if not args.check:
                    f.write_text(new)
    for f in changed:
        print(("would fix: " if args.check else "fixed: ") + str(f))
    return 1 if changed and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
