"""
Fast discovery for the simulated experiments: a Fast DDS profile.

Every run of ``run_experiments`` creates new DDS participants (one per node:
a node host runs each node afresh, with a fresh rclpy context).  With Fast
DDS's defaults a new participant announces itself 5 times 100 ms apart and
then every 3 s; a peer that misses the first burst -- on a busy machine, or
one not yet listening -- sees it only at the next periodic announcement, and
the runner measured 1.7-3.5 s of each run's start-up spent there (the plant
seeing its third ``flow_rates`` subscriber).  :data:`PROFILE` announces 10
times 50 ms apart, then every 0.25 s.  Its lease is 5 s instead of 20 s: a
node that stops cleanly leaves the graph at once by its goodbye message,
but one whose goodbye is lost (or whose process was killed) stays in the
graph until its lease ends, and with 20 s the next run's wait for the
previous run's nodes to leave (``GONE_TIMEOUT_S``, 20 s) would fail ("nodes
[...] are still in the ROS graph").  The traffic is a few small packets a
second per participant on the local machine.

:func:`discovery_env` writes the profile into the results folder and points
``FASTRTPS_DEFAULT_PROFILES_FILE`` (Fast DDS 2.x, Jazzy's) at it, unless the
user already chose a profile file or another RMW.  No rclpy here.

The same profile serves the shell scripts (``scripts/*.sh``, the nodes a lab
user starts): ``scripts/setup.sh`` writes it to :data:`INSTALLED` (``python
-m microflu_experiments.dds_profile PATH``) and ``scripts/env.sh`` points
``FASTRTPS_DEFAULT_PROFILES_FILE`` at it under the same conditions.  With
Fast DDS's default timing a plant (or driver) restarted after a kill -9 and
the filter found each other up to 2.8 s after it published again, and the
loop took up to 4.4 s to be back within 0.1 uL/s; with this profile
1.4-2.1 s (docs/faults.md).
"""

from __future__ import annotations

from pathlib import Path

#: the Fast DDS XML profile (default participant profile: every node gets it)
PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by microflu_experiments.dds_profile: fast participant discovery
     for the runner's simulated graphs (see that module) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="microflu_fast_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""
#: where scripts/setup.sh writes the profile for scripts/env.sh (relative to the checkout)
INSTALLED = "ros2_ws/install/microflu_fastdds_discovery.xml"
#: the variables through which a user chooses a Fast DDS profile themselves
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def _ours(path: str) -> bool:
    """``path`` is a profile this module wrote (its comment says so)."""
    try:
        return "written by microflu_experiments.dds_profile" in Path(path).read_text()[:200]
    except OSError:
        return False


def discovery_env(folder: Path, env) -> str:
    """
    Point ``env`` (e.g. ``os.environ``, before any participant exists) at
    :data:`PROFILE`, written to ``folder/fastdds_discovery.xml``; returns
    what was done, for the runner's log.  Nothing changes when ``env``
    already names a profile file of the user's or an RMW other than Fast
    DDS; one that an earlier run in this process wrote is replaced (a
    program that runs experiments one after another, e.g. a test session,
    must not inherit the previous results folder's file).
    """
    chosen = [v for v in PROFILE_VARIABLES if env.get(v) and not _ours(env[v])]
    if chosen:
        return f"DDS profile: {chosen[0]}={env[chosen[0]]} (yours)"
    rmw = env.get("RMW_IMPLEMENTATION", "")
    if rmw and rmw != "rmw_fastrtps_cpp":
        return f"DDS profile: the defaults of {rmw}"
    path = Path(folder) / "fastdds_discovery.xml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(PROFILE)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    return f"DDS profile: fast discovery ({path})"


def without_ours(env) -> None:
    """
    Remove from ``env`` a profile variable that points at a profile of ours.

    For Fast DDS's default timing (``fault_campaign --default-discovery``); a
    user's own profile stays.
    """
    for v in PROFILE_VARIABLES:
        if env.get(v) and _ours(env[v]):
            del env[v]


def main(argv=None) -> int:
    """``python -m microflu_experiments.dds_profile PATH``: write :data:`PROFILE` to PATH."""
    import sys
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m microflu_experiments.dds_profile PATH", file=sys.stderr)
        return 2
    path = Path(args[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != PROFILE:
        path.write_text(PROFILE)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
