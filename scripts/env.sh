# Source me: puts the workspace (and, without a system ROS 2, the venv's ROS 2
# wheels) on the paths.  Used by every script in this folder.
MICROFLU_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export MICROFLU_ROOT
if [ -z "${ROS_DISTRO:-}" ] && [ -d "$MICROFLU_ROOT/.venv" ]; then
  # No system ROS 2: ROS 2 Jazzy comes from PyPI wheels in the project venv.
  # shellcheck disable=SC1091
  . "$MICROFLU_ROOT/.venv/bin/activate"
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
fi
if [ -f "$MICROFLU_ROOT/ros2_ws/install/setup.bash" ]; then
  # colcon's setup scripts reference unset variables; relax nounset meanwhile
  case $- in *u*) _mf_nounset=1; set +u ;; *) _mf_nounset=0 ;; esac
  # shellcheck disable=SC1091
  . "$MICROFLU_ROOT/ros2_ws/install/setup.bash"
  [ "$_mf_nounset" = 1 ] && set -u
  unset _mf_nounset
fi
# Fast DDS: the experiments' fast-discovery profile (written by scripts/setup.sh;
# see microflu_experiments/dds_profile.py), unless a profile file or another RMW
# was chosen: a restarted node and its peers find each other in 0.25 s, not 3 s.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
   && { [ -z "${RMW_IMPLEMENTATION:-}" ] || [ "$RMW_IMPLEMENTATION" = rmw_fastrtps_cpp ]; } \
   && [ -f "$MICROFLU_ROOT/ros2_ws/install/microflu_fastdds_discovery.xml" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$MICROFLU_ROOT/ros2_ws/install/microflu_fastdds_discovery.xml"
fi
# Keep discovery on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1
# One OpenBLAS thread: the project's matrices are tiny (a few states), and with
# the default (one thread per core) a worker thread spins on them and takes a
# core from the others; the in-process loop took 7-27 % less CPU
# (docs/speed.md).  Set OPENBLAS_NUM_THREADS yourself to override.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
