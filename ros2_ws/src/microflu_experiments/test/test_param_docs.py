"""
The README's parameter sections and config/<node>.yaml are what the
parameter tables write (python -m microflu_common.param_docs --write
regenerates them).
"""

from pathlib import Path

from microflu_common.graph import GRAPH
from microflu_common.param_docs import drift, table_docs
from microflu_plant.bench import load_bench

ROOT = Path(__file__).resolve().parents[4]


def test_every_node_of_the_graph_with_parameters_has_a_table_and_a_file():
    docs = table_docs()
    assert set(docs) == {e.name for e in GRAPH.entries if e.table}
    for doc in docs.values():
        if doc.params_file:
            assert (ROOT / "config" / doc.params_file).exists(), doc.params_file


def test_readme_and_params_files_match_the_tables():
    problems = drift(ROOT, table_docs(), load_bench(ROOT / "config" / "bench.yaml"))
    assert problems == [], ("run: python -m microflu_common.param_docs --write\n"
                            + "\n".join(problems))
