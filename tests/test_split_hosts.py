"""The graph split across two hosts: two Linux network namespaces joined by
a veth pair stand for two machines on one LAN.  Host A (10.77.0.1) runs the
simulated bench (``plant_node``, wall clock, as the driver would on the rig
PC); host B (10.77.0.2) runs the filter, the MPC and the recorder.  DDS goes
over UDP only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: no shared memory
between the "hosts"), discovery by unicast to the other host
(``ROS_STATIC_PEERS``) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``.  The
closed loop reaches the setpoints: the bag recorded on host B holds the
flows measured on host A, their last 2 s within 0.1 uL/s of the setpoints,
and the commands computed on B arrived at A (the plant's regulator
pressures in those flows follow them).

Needs root and ``ip`` (``ip netns``); skipped with the reason otherwise.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import numpy as np
import pytest
from microflu_common.graph import GRAPH
from microflu_experiments.bagdata import load_bag
from microflu_experiments.process_graph import NodeSpec, spawn, stop_process
from ros_harness import CONFIG

SETPOINTS_UL_S = [1.0, 2.0, 3.0]
RUN_S = 14.0
ADDR = {"a": "10.77.0.1", "b": "10.77.0.2"}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns)")
    if shutil.which("ip") is None:
        pytest.skip("needs the 'ip' command (iproute2) for network namespaces")
    tag = str(os.getpid() % 100000)
    ns = {h: f"mf{h}{tag}" for h in "ab"}
    veth = {h: f"mfv{h}{tag}" for h in "ab"}
    try:
        for h in "ab":
            _ip("netns", "add", ns[h])
        _ip("link", "add", veth["a"], "type", "veth", "peer", "name", veth["b"])
        for h in "ab":
            _ip("link", "set", veth[h], "netns", ns[h])
            _ip("-n", ns[h], "addr", "add", f"{ADDR[h]}/24", "dev", veth[h])
            _ip("-n", ns[h], "link", "set", veth[h], "up")
            _ip("-n", ns[h], "link", "set", "lo", "up")
    except subprocess.CalledProcessError as exc:
        for h in "ab":
            subprocess.run(["ip", "netns", "del", ns[h]], capture_output=True)
        pytest.skip(f"cannot set up network namespaces here: {exc.stderr.strip()}")
    yield ns
    for h in "ab":
        subprocess.run(["ip", "netns", "del", ns[h]], capture_output=True)


def _spec(name: str, **params) -> NodeSpec:
    entry = GRAPH.node(name)
    bench = {} if name == "recorder" else {"bench_file": str(CONFIG / "bench.yaml")}
    return NodeSpec.of(entry, CONFIG / entry.params_file, {**bench, **params})


def test_plant_on_one_host_filter_mpc_recorder_on_the_other_close_the_loop(hosts, tmp_path):
    domain = str(100 + os.getpid() % 100)
    env = {h: {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
               "ROS_STATIC_PEERS": ADDR["b" if h == "a" else "a"],
               "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_HOME": str(tmp_path / f"home_{h}")}
           for h in "ab"}
    bag = tmp_path / "bag_on_b"
    nodes = [("b", _spec("recorder", bag_path=str(bag))), ("b", _spec("kalman")),
             ("b", _spec("mpc", flow_setpoints_ul_s=SETPOINTS_UL_S)),
             ("a", _spec("plant", clock_mode="wall"))]
    procs = []
    try:
        for host, spec in nodes:
            cmd = ["ip", "netns", "exec", hosts[host], *spec.command()]
            procs.append((spec.name, spawn(cmd, tmp_path / f"{spec.name}.log", env[host],
                                           header=True)))
        time.sleep(RUN_S)
        alive = {name: p.poll() is None for name, p in procs}
    finally:
        codes = {name: stop_process(p) for name, p in reversed(procs)}
    logs = {p.name: p.read_text()[-2000:] for p in tmp_path.glob("*.log")}
    assert all(alive.values()), (alive, logs)
    assert set(codes.values()) == {0}, (codes, logs)
    data = load_bag(bag)
    flows, commands = data.series("flow_rates"), data.series("pressure_commands")
    assert flows is not None and commands is not None, (data.topics, logs)
    assert len(commands.t) > 20 and len(flows.t) > 50, logs
    last = flows.t >= flows.t[-1] - 2.0
    q = flows.velocity[last] * 1e9
    np.testing.assert_allclose(q.mean(axis=0), SETPOINTS_UL_S, atol=0.1)
    # the regulators on host A follow the commands computed on host B
    assert np.all(flows.effort[last].mean(axis=0) > 1000.0)
