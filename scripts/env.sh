# shellcheck shell=bash
# Sourced by the scripts in scripts/ (not meant for users): brings .venv and the built
# workspace up to date, then puts both into the current shell's environment.
#
# ROS wheels quirk (see docs/install.md): the ros-wheels-bootstrapper .pth re-executes every
# venv Python once to set LD_LIBRARY_PATH, guarded by _ROS_WHEELS_BOOTSTRAP_COMPLETE. We set
# both here, once and in a fixed order, so no process re-executes and every child process
# (subprocess.Popen, console scripts) inherits a consistent pair. Code that starts children
# with a hand-built env= must copy both variables (or start from os.environ).

_formation_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

if ! "$_formation_root/scripts/setup" --check 2>/dev/null; then
    # Progress lines go to stderr so that tools' stdout stays clean.
    "$_formation_root/scripts/setup" >&2 || {
        echo "env.sh: scripts/setup failed; see above" >&2
        return 1 2>/dev/null || exit 1
    }
fi

# venv activate and colcon's setup.bash read unset variables: run them without `set -u`.
case $- in *u*) _formation_had_u=1 ;; *) _formation_had_u=0 ;; esac
set +u

# shellcheck disable=SC1091
source "$_formation_root/.venv/bin/activate"

_formation_ld="$VIRTUAL_ENV/lib"
for _formation_d in "$VIRTUAL_ENV"/lib/python3.*/site-packages/ros_*.libs; do
    [ -d "$_formation_d" ] && _formation_ld="$_formation_ld:$_formation_d"
done
export LD_LIBRARY_PATH="$_formation_ld${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

# shellcheck disable=SC1091
source "$_formation_root/install/setup.bash"

# The venv is the underlying ROS prefix; colcon's setup.bash does not chain it (it has no
# local_setup.* files), so append it for ament_index lookups (rmw implementation, msgs).
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac

# One BLAS thread per process: the matrices here are small (the ranging least squares: 100 unknowns at
# 50 UAVs), and OpenBLAS's threads spinning on cores that a flight's other processes need cost more than
# they give (docs/design.md, "Speed: the levers"). Set OPENBLAS_NUM_THREADS yourself to override.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"

# Python keeps the bytecode it compiles (in __pycache__ beside each module, which git ignores): a flight starts
# a dozen processes or more, each importing some 60 modules of the workspace, and with PYTHONDONTWRITEBYTECODE
# in the caller's environment each compiled them afresh, about 0.1 s of CPU a process (docs/design.md, "Speed:
# the levers").
unset PYTHONDONTWRITEBYTECODE

[ "$_formation_had_u" = 1 ] && set -u
export FORMATION_ROOT="$_formation_root"
unset _formation_root _formation_had_u _formation_ld _formation_d
