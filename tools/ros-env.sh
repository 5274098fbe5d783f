# Sourced by tools/test, tools/demo and tools/ros2run: run inside the project venv with loopback-only
# DDS discovery unless the caller chose otherwise.
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${CELL_INJECTION_VENV:-$ROOT/.venv}
export VIRTUAL_ENV=$VENV PATH=$VENV/bin:$PATH
export AMENT_PREFIX_PATH=${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VENV
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
unset ROS_LOCALHOST_ONLY   # deprecated; it would override the range above

# Killed DDS processes leave /dev/shm/fastrtps_* segments behind. Remove them only when no running
# process has any of them open or mapped (other ROS processes may be using theirs).
clean_stale_fastrtps_shm() {
    compgen -G '/dev/shm/fastrtps_*' >/dev/null || return 0
    if grep -qs '/dev/shm/fastrtps_' /proc/[0-9]*/maps ||
       [[ -n $(find /proc/[0-9]*/fd -lname '/dev/shm/fastrtps_*' -print -quit 2>/dev/null) ]]; then
        return 0
    fi
    rm -f /dev/shm/fastrtps_* 2>/dev/null || true
}

# Pick a ROS_DOMAIN_ID base that no other concurrent tools/test run on this machine holds: bases
# 10, 20, ..., 90, each guarded by a lock held until the calling shell exits; the test fixtures add
# the pytest-xdist worker number (0-9) to the base. Call it in the running shell (not in $(...)):
# it sets ROS_DOMAIN_ID and keeps the lock on file descriptor 8.
claim_domain_base() {
    local slot
    for slot in 1 2 3 4 5 6 7 8 9; do
        exec 8>"${TMPDIR:-/tmp}/cell_injection_domain_$slot.lock"
        if flock -n 8; then
            export ROS_DOMAIN_ID=$((slot * 10))
            return 0
        fi
        exec 8>&-
    done
    export ROS_DOMAIN_ID=95   # all slots busy: share one
}
