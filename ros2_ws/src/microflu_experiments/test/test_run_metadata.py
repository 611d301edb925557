"""What a bag says about the run that made it: the runner's metadata, as the
recorder's ``custom_data`` parameter (through a real command line) and in an
in-process run's bag."""

import hashlib
import subprocess
from pathlib import Path

import pytest
import yaml

from microflu_common.graph import GRAPH
from microflu_experiments.bag import BagReader
from microflu_experiments.inprocess import Loop
from microflu_experiments.process_graph import NodeSpec
from microflu_experiments.recording import parse_custom_data
from microflu_experiments.run_metadata import (KEYS, custom_data_entries, file_sha256,
                                               git_revision, run_metadata)
from microflu_experiments.sim_graph import SimRun, role_parameters

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = CONFIG / "bench.yaml"
ARGV = ["run_experiments", "--profiles", "triangle,steps", "--set", "mpc.alpha=1.0e-6",
        "--results", "/tmp/a b"]


def _meta(**kw):
    return run_metadata(profile="triangle", controller="pi", seed=7, bench_file=BENCH,
                        profiles_file=CONFIG / "profiles.yaml", argv=ARGV, **kw)


def test_metadata_names_the_run_and_hashes_the_bench():
    meta = _meta()
    assert tuple(meta) == KEYS
    assert meta["profile"] == "triangle" and meta["controller"] == "pi" and meta["seed"] == "7"
    assert meta["bench_file"] == str(BENCH.resolve())
    assert meta["bench_sha256"] == hashlib.sha256(BENCH.read_bytes()).hexdigest()
    assert meta["command_line"] == ("run_experiments --profiles triangle,steps --set "
                                    "mpc.alpha=1.0e-6 --results '/tmp/a b'")
    head = subprocess.run(["git", "-C", str(CONFIG), "rev-parse", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    assert meta["microflu_git_revision"].split("-")[0] == head and len(head) == 40


def test_a_plant_bench_of_its_own_is_named_too(tmp_path):
    other = tmp_path / "perturbed.yaml"
    other.write_bytes(BENCH.read_bytes() + b"\n# perturbed\n")
    meta = _meta(plant_bench=other)
    assert meta["plant_bench_file"] == str(other) and meta["plant_bench_sha256"] == \
        file_sha256(other) != meta["bench_sha256"]
    assert "plant_bench_file" not in _meta(plant_bench=BENCH)


def test_outside_a_repository_the_revision_says_why(tmp_path):
    assert git_revision(str(tmp_path)).startswith("unknown: ")


def test_a_missing_bench_is_an_os_error(tmp_path):
    with pytest.raises(OSError):
        run_metadata(profile="p", controller="mpc", seed=0, bench_file=tmp_path / "none",
                     profiles_file=tmp_path / "p.yaml")


def test_keys_that_cannot_be_read_back_are_refused():
    with pytest.raises(ValueError, match=r"custom_data keys must be non-empty and without "
                                         r"'=', got \['a=b'\]"):
        custom_data_entries({"a=b": "1"})


def test_the_recorder_command_line_carries_it_intact():
    """The -p value is a YAML sequence: commas, quotes and '=' in the command
    line must come back as the same strings."""
    meta = _meta()
    run = SimRun(bag=Path("/r/bag"), duration_s=1, seed=7, nominal_bench=BENCH,
                 plant_bench=BENCH, profile_file=CONFIG / "profiles.yaml",
                 profile_name="triangle", metadata=meta)
    (recorder,) = GRAPH.sim("pi").role("recorder")
    spec = NodeSpec.of(recorder, None, role_parameters(recorder, GRAPH.sim("pi"), run))
    cmd = spec.command()
    (value,) = [a.split(":=", 1)[1] for a in cmd if a.startswith("custom_data:=")]
    assert parse_custom_data(yaml.safe_load(value)) == meta


def test_an_in_process_bag_carries_it(tmp_path):
    meta = _meta()
    run = SimRun(bag=tmp_path / "bag", duration_s=0.5, seed=7, nominal_bench=BENCH,
                 plant_bench=BENCH, profile_file=CONFIG / "profiles.yaml",
                 profile_name="triangle", metadata=meta)
    Loop(GRAPH.sim("pi"), run, lambda e: None if e.params_file is None
         else CONFIG / e.params_file, {}).execute()
    assert BagReader(tmp_path / "bag").custom_data == meta
    doc = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    assert doc["rosbag2_bagfile_information"]["custom_data"] == meta
