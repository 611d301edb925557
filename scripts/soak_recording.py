#!/usr/bin/env python3
"""Soak test of the recorder: one long simulated lockstep run (plant + kalman +
mpc + reference + recorder, through run_experiments) and, per topic, what was
published against what the bag holds.

* **published** for the loop's topics: the plant steps on a fixed grid from
  t = 0 to the duration, and every node answers every step, so each loop topic
  has ``duration / dt + 1`` messages stamped on that grid (the oracle, from the
  duration alone); **recorded**: the bag's count, **missing**: grid stamps not
  in the bag, **duplicates**: stamps recorded twice.
* **log time off**: messages whose log time (the simulated time at reception)
  is more than one step after their stamp -- what a lost ``/clock`` did (the
  1800 s run's "gap" of 16-28 messages near t = 1615 s).
* the recorder's own loss counters (bag custom_data) and its memory (VmRSS of
  its process, sampled every few seconds: growth from 10 % of the run to the end).

    scripts/soak_recording.py [--duration 7200] [--domain-id 58] [--keep DIR]

Exit status 1 if anything is missing, duplicated, misplaced or counted as lost.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from microflu_common.topics import JOINT_TOPICS
from microflu_experiments.bag import BagReader
from microflu_experiments.msgdefs import cdr_stamp_ns

ROOT = Path(__file__).resolve().parents[1]
PROFILE = "soak_steps"


def write_config(dst: Path, duration_s: float) -> None:
    """The project's config folder with one extra steps profile of ``duration_s``."""
    shutil.copytree(ROOT / "config", dst)
    times = np.linspace(0.0, duration_s, 9)[:-1]
    lines = [[[float(t), float(1.0 + (k + i) % 3)] for i, t in enumerate(times)]
             for k in range(3)]
    profiles = yaml.safe_load((dst / "profiles.yaml").read_text())
    profiles[PROFILE] = {"kind": "steps", "duration": float(duration_s), "lines": lines}
    (dst / "profiles.yaml").write_text(yaml.safe_dump(profiles))


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                kids = []
            out.extend(kids)
            todo.extend(kids)
    return out


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def recorder_pid(root_pid: int) -> int | None:
    """The process (among the runner's) whose command line runs the recorder."""
    for p in descendants(root_pid):
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(c.endswith(b"/recorder") or c == b"recorder" for c in cmd):
            return p
    return None


def sample_memory(proc: subprocess.Popen, samples: list, period_s: float = 2.0) -> None:
    """(wall s, recorder VmRSS KiB) every ``period_s`` while ``proc`` runs."""
    t0 = time.monotonic()
    while proc.poll() is None:
        pid = recorder_pid(proc.pid)
        kib = rss_kib(pid) if pid else None
        if kib:
            samples.append((time.monotonic() - t0, pid, kib))
        time.sleep(period_s)


def grid_table(bag: Path, duration_s: float, dt_s: float) -> tuple[list, int, BagReader]:
    """Per topic: (topic, published, recorded, missing, duplicates, log time off);
    the grid is the header stamps (the publish time is the send time)."""
    reader = BagReader(bag)
    n = int(round(duration_s / dt_s)) + 1
    rows, bad = [], 0
    for topic in sorted(reader.topics):
        stamps, logs = [], []
        joint = topic.lstrip("/") in JOINT_TOPICS
        for m in reader.messages([topic]):
            stamps.append(cdr_stamp_ns(m.data) if joint else m.publish_time_ns)
            logs.append(m.log_time_ns)
        if not joint:
            rows.append((topic, "-", len(stamps), "-", "-", "-"))
            continue
        k = np.rint(np.array(stamps) / (dt_s * 1e9)).astype(np.int64)
        missing = n - len(np.unique(k))
        dup = len(k) - len(np.unique(k))
        off = int(np.sum(np.array(logs) - np.array(stamps) > 1.5 * dt_s * 1e9))
        rows.append((topic, n, len(stamps), missing, dup, off))
        bad += missing + dup + off
    return rows, bad, reader


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=7200.0, help="simulated s")
    ap.add_argument("--dt", type=float, default=0.1, help="the plant's sample period, s")
    ap.add_argument("--domain-id", type=int, default=58)
    ap.add_argument("--keep", type=Path, default=None, help="keep the results here")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="soak_"))
    write_config(work / "config", args.duration)
    results = args.keep or work / "results"
    cmd = [sys.executable, "-m", "microflu_experiments.run_experiments", "--config-dir",
           str(work / "config"), "--profiles", PROFILE, "--controllers", "mpc",
           "--results", str(results), "--domain-id", str(args.domain_id),
           "--fresh-processes"]
    t0 = time.monotonic()
    with open(work / "runner.log", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        mem: list = []
        watcher = threading.Thread(target=sample_memory, args=(proc, mem), daemon=True)
        watcher.start()
        code = proc.wait()
    wall = time.monotonic() - t0
    if code != 0:
        print((work / "runner.log").read_text()[-3000:], file=sys.stderr)
        print(f"soak: run_experiments exited {code}", file=sys.stderr)
        return 2
    rows, bad, reader = grid_table(results / f"{PROFILE}_mpc" / "bag", args.duration, args.dt)
    print(f"soak: {args.duration:.0f} s simulated in {wall:.0f} s wall, "
          f"{reader.message_count} messages")
    print(f"{'topic':22s} {'published':>10s} {'recorded':>10s} {'missing':>8s} "
          f"{'dupl.':>6s} {'log off':>8s}")
    for r in rows:
        print(f"{r[0]:22s} {r[1]!s:>10s} {r[2]!s:>10s} {r[3]!s:>8s} {r[4]!s:>6s} {r[5]!s:>8s}")
    loss = {k: v for k, v in reader.custom_data.items() if k.startswith(("loss", "recorder"))}
    print("recorder's counters:", loss)
    lost = any(loss.get(k, "none") != "none" for k in
               ("loss_sample_lost", "loss_queue_overflows", "loss_stamp_gaps"))
    lost = lost or loss.get("recorder_dropped", "0") != "0"
    if mem:
        pids = {p for _, p, _ in mem}
        late = [m for m in mem if m[0] >= 0.1 * mem[-1][0]]
        growth = (late[-1][2] - late[0][2]) / 1024
        print(f"recorder VmRSS: {late[0][2] / 1024:.1f} MiB at {late[0][0]:.0f} s wall, "
              f"{late[-1][2] / 1024:.1f} MiB at {late[-1][0]:.0f} s: growth {growth:.2f} MiB "
              f"({len(mem)} samples, pid {sorted(pids)})")
    print("soak: OK" if not bad and not lost else "soak: LOSS")
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if not bad and not lost else 1


if __name__ == "__main__":
    sys.exit(main())
