# Source this to use the set-up tree: the venv, the colcon install, an isolated ROS graph.
#   . scripts/env.sh
_here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$_here/.venv/bin/activate"
# colcon's setup script reads unset variables; relax nounset while sourcing it.
case $- in *u*) _nounset=1; set +u ;; *) _nounset=0 ;; esac
# shellcheck disable=SC1091
. "$_here/install/setup.bash"
[ "$_nounset" = 1 ] && set -u
export AMENT_PREFIX_PATH="$_here/install/chem_apc:$_here/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# the package's executables (chem_apc_bag, chem_apc_study, chem_apc_train, the nodes) as
# commands, as a full ROS install's 'ros2 run chem_apc <exe>' finds them
export PATH="$_here/install/chem_apc/lib/chem_apc:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
unset _here _nounset
