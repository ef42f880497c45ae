# Source me (bash/zsh): `source sim_bridge/env.sh` after sim_bridge/setup_venv.sh.
# Exports the environment the sim bridge and the rclpy tests need:
#   RZ_VENV, RZ_PYTHON        the venv and its Python (always run "$RZ_PYTHON", not python3:
#                             the venv's bootstrapper sets LD_LIBRARY_PATH for the ROS wheels)
#   AMENT_PREFIX_PATH         the venv prefix (ament_index_python finds rz_msgs and the wheels)
#   ROS_AUTOMATIC_DISCOVERY_RANGE  LOCALHOST unless already set (keeps DDS discovery on this host)
#   XDG_RUNTIME_DIR           a private 0700 folder in the cache unless a usable one is set
# It changes nothing else (no PATH change, no activation) and never exits the calling shell.
_rz_cache="${RZ_CACHE:-$HOME/.cache/robustzero}"
export RZ_VENV="${RZ_VENV:-$_rz_cache/venv}"
export RZ_PYTHON="$RZ_VENV/bin/python"
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$RZ_VENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$RZ_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "${XDG_RUNTIME_DIR}" ] || [ ! -w "${XDG_RUNTIME_DIR}" ]; then
  export XDG_RUNTIME_DIR="$_rz_cache/xdg-runtime-$(id -u)"
  mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
fi
if [ ! -x "$RZ_PYTHON" ]; then
  echo "env.sh: warning: $RZ_PYTHON does not exist yet; run sim_bridge/setup_venv.sh" >&2
fi
unset _rz_cache
