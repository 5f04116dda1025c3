# Source this file (bash or zsh) to use the RISoUAV workspace: ROS 2 Jazzy from the venv's
# wheels, the built risouav packages, and their executables on PATH.
if [ -n "${BASH_SOURCE:-}" ]; then
    _risouav_ws="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
else
    _risouav_ws="$(cd "$(dirname "$0")" && pwd)"
fi
_risouav_venv="$_risouav_ws/venv"
_risouav_inst="$_risouav_ws/install"
_risouav_prepend() {  # var value: put value first in a colon list, once
    eval "_cur=\${$1:-}"
    case ":$_cur:" in *":$2:"*) ;; *) eval "export $1=\"$2\${_cur:+:\$_cur}\"" ;; esac
}
_risouav_prepend AMENT_PREFIX_PATH "$_risouav_venv"
_risouav_prepend CMAKE_PREFIX_PATH "$_risouav_venv"
_risouav_prepend AMENT_PREFIX_PATH "$_risouav_inst"
_risouav_prepend CMAKE_PREFIX_PATH "$_risouav_inst"
_risouav_prepend LD_LIBRARY_PATH "$_risouav_venv/lib"
_risouav_prepend LD_LIBRARY_PATH "$_risouav_inst/lib"
_risouav_prepend PYTHONPATH "$_risouav_inst/lib/python3.11/site-packages"
_risouav_prepend PATH "$_risouav_venv/bin"
# --symlink-install leaves egg-links (not .pth files) for the Python packages: follow them.
for _f in "$_risouav_inst"/lib/python3.11/site-packages/*.egg-link; do
    [ -f "$_f" ] && _risouav_prepend PYTHONPATH "$(head -n 1 "$_f")"
done
for _d in "$_risouav_inst"/lib/risouav_*; do
    [ -d "$_d" ] && _risouav_prepend PATH "$_d"
done
export RISOUAV_WS="$_risouav_ws"
export RISOUAV_ROOT="$(cd "$_risouav_ws/.." && pwd)"
export ROS_DISTRO=jazzy ROS_VERSION=2 ROS_PYTHON_VERSION=3
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _risouav_ws _risouav_venv _risouav_inst _d _f _cur
unset -f _risouav_prepend
