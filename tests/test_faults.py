"""Fault injection into the running lockstep MPC loop (issue 15, items 1 and 4).

The loop of ``scripts/fault_campaign.py`` (plant -> fault relay -> kalman ->
mpc, in one executor) with 2 s of each of the issue's faults on the meter
stream: 1e3 m^3/s readings, -5 uL/s readings, stamps 1e6 s in the future.
Asserted per fault: no command outside the bench's pressure bounds, the
loop back within 0.1 uL/s of the setpoints (1 s mean of the true flows)
within 3 s of the fault's end, the filter's WARN/ERROR on /diagnostics within
1 s (wall and simulated) of the first corrupted sample, and nothing
downstream fed a rejected reading: the MPC's output-disturbance estimate
stays below 1 uL/s (a 1e3 m^3/s reading through a 1 s filter would make it
~1e11 uL/s).  Without faults: not one sample rejected.  And the plant alone:
absurd commands (1e9, -1e6 Pa) are clamped to the regulators' range.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.plant_node import PlantNode
from ros_harness import CONFIG, ROOT, RosHarness
from sensor_msgs.msg import JointState
from rclpy.parameter import Parameter

sys.path.insert(0, str(ROOT / "scripts"))
import fault_campaign as fc  # noqa: E402

BENCH_FILE = str(CONFIG / "bench.yaml")
BENCH = load_bench(BENCH_FILE)
BOUNDS = (BENCH.limits.pressure_min_pa, BENCH.limits.pressure_max_pa)


@pytest.mark.slow
def test_issue_faults_are_rejected_reported_and_recovered():
    faults = fc.schedule(["absurd", "backward", "future_stamp"], settle_s=6.0, fault_s=2.0,
                         gap_s=6.0)
    duration = faults[-1].end_s + 6.0
    rec = fc.run_loop(faults, duration, seed=2)
    rows = fc.evaluate(rec, faults, duration, band_ul_s=0.1, p_bounds=BOUNDS)
    print("\n" + fc.table(rows))
    for row in rows:
        assert row.commands_in_bounds, row
        assert row.recovery_s <= 3.0, row
        assert row.kalman_level == 2, row          # 10 rejections in a row: ERROR
        assert row.detect_wall_ms <= 1000.0 and row.detect_sim_s <= 1.0, row
    assert all(lo <= v <= hi for _, u in rec["commands"] for v in u for lo, hi in [BOUNDS])
    # 20 samples per fault, each rejected for its own reason, nothing else
    assert rec["rejected"] == {"bounds": 40, "stamp": 20, "nis": 0, "unreadable": 0}
    # the estimates of rejected samples said so (9 per fault before the ERROR
    # stops them) and the offset filter never saw a corrupted reading
    assert rec["matcher_rejected"] == 27
    assert np.max(np.abs(rec["output_disturbance_m3_s"])) < 1.0e-9
    assert rec["clamped_commands"] == 0


@pytest.mark.slow
def test_nominal_noisy_loop_rejects_nothing():
    """40 s of the paper's noisy meters (0.1 uL/s) at the setpoints: the gate
    with its defaults rejects no sample (scripts/fault_campaign.py's loop)."""
    rec = fc.run_loop([], 40.0, seed=3)
    assert rec["measurements"] >= 400
    assert rec["rejected"] == {"bounds": 0, "stamp": 0, "nis": 0, "unreadable": 0}
    assert rec["matcher_rejected"] == 0


def test_plant_clamps_absurd_commands_to_the_regulators_range():
    """The plant in lockstep, this test as the controller answering every
    sample with 1e9 / -1e6 / 5e3 Pa: the model only ever sees the range ends
    (regulator pressures within the bench limits), counted, WARN."""
    full = FullModel(BENCH)
    with RosHarness() as h:
        ctrl = h.node("absurd_controller")
        ctrl.set_parameters([Parameter("use_sim_time", value=True)])
        pub = ctrl.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        states = []
        ctrl.create_subscription(JointState, rc.FLOW_RATES, lambda m: pub.publish(
            rc.joint_state(m.header.stamp, BENCH.line_names, effort=[1e9, -1e6, 5e3])),
            rc.SENSOR_QOS)
        ctrl.create_subscription(JointState, rc.PLANT_STATE,
                                 lambda m: states.append(np.array(m.position)), rc.COMMAND_QOS)
        plant = h.add(PlantNode, parameters={"bench_file": BENCH_FILE, "clock_mode": "sim",
                                             "lockstep": True, "start_wait_s": 0.3,
                                             "sim_duration_s": 3.0})
        h.spin_until(lambda: plant.sim_time_ns >= 3.0e9 - 1, timeout_s=60, what="3 s of plant")
        h.spin_for(0.2)
        status = plant.diagnostics.update()
    p_reg = np.array([full.regulator_pressures(x) for x in states])
    assert len(states) >= 30 and np.all(np.isfinite(p_reg))
    assert p_reg.max() <= BOUNDS[1] * (1 + 1e-6) and p_reg.min() >= BOUNDS[0] - 1e-6 * BOUNDS[1]
    assert p_reg[-1, 0] > 0.9 * BOUNDS[1] and p_reg[-1, 1] < 0.05 * BOUNDS[1]
    assert plant.command.tolist() == [BOUNDS[1], BOUNDS[0], 5e3]
    assert plant.envelope.clamped_commands >= 30
    assert status.level == rc.WARN and "commands clamped to the regulators' range" in status.message


@pytest.mark.slow
def test_kill_9_and_restart_of_the_controller_is_bumpless_and_keeps_the_setpoints(tmp_path):
    """scripts/fault_campaign.py's wall-clock loop as processes (plant,
    kalman, mpc, recorder), setpoints set live, then ``kill -9`` of the MPC and
    a restart with the same command line: on the stamps of every
    ``pressure_commands`` no move faster than the rate limit (the restarted
    MPC starts from the regulators' read-back, not from 0 Pa), the commands
    inside the bench's bounds, the live setpoints in force again (the state
    file the killed MPC left), and the loop back within 0.1 uL/s within 3 s
    of the restart."""
    rec, events = fc.run_kill_campaign(["mpc"], tmp_path, settle_s=6.0, after_s=4.0)
    [row] = fc.evaluate_kills(rec, events)
    print("\n" + fc.kill_table([row]))
    assert row.max_rate_pa_s <= BENCH.limits.pressure_rate_max_pa_s * (1 + 1e-9), row
    assert BOUNDS[0] <= row.min_command_pa and row.max_command_pa <= BOUNDS[1], row
    assert row.setpoints_kept, row
    assert row.recovery_s <= 3.0, row
    restart_log = (tmp_path / "mpc.restart.log").read_text()
    assert "resuming the live settings of the previous controller" in restart_log
    assert "starting from the applied pressures (flow_rates effort)" in restart_log
