# Shared helpers of the launchers and the ROS CI suite (source me from bash).
#   rz_setup            venv (sim_bridge/setup_venv.sh) + `cargo build -p rz_node`; sets RZ_BIN
#   rz_setup_secure     rz_setup, then the nodes built with DDS Security (`--features secure`),
#                       copied to $RZ_SECURE_BIN (target/secure-bin); sets RZ_SECURE_BIN
#   rz_secured KS D CMD…  execs CMD in domain D with DDS Security enforced from keystore KS
#                       (the enclave: CMD's `--ros-args --enclave /e`, or
#                       ROS_SECURITY_ENCLAVE_OVERRIDE); `rz_start NAME rz_secured KS D CMD…`
#   rz_unsecured CMD…   execs CMD with no ROS_SECURITY_* variable (the rclpy bridge)
#   rz_domain           a ROS_DOMAIN_ID unique to this shell (100..199 unless ROS_DOMAIN_ID is set)
#   rz_start NAME CMD…  starts CMD in the background, stdout → $RZ_LOG/NAME.out, stderr → NAME.err
#   rz_stop NAME [S]    SIGTERM, then SIGKILL after S seconds (default 5). (Background jobs of a
#                       non-interactive shell ignore SIGINT, so Ctrl-C reaches them via this.)
#   rz_stop_all         rz_stop for everything started, in reverse order
#   rz_json NAME KEY    the summary line of NAME.out whose first key is KEY
RZ_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RZ_PIDS=()
RZ_NAMES=()

rz_say() { echo "[launch] $*" >&2; }

rz_setup() {
  local setup_limit="${RZ_SETUP_LIMIT_S:-900}" build_limit="${RZ_BUILD_LIMIT_S:-3600}"
  rz_say "sim_bridge/setup_venv.sh (limit ${setup_limit} s)"
  timeout --kill-after=10 "$setup_limit" bash "$RZ_REPO/sim_bridge/setup_venv.sh" >&2 || {
    rz_say "ERROR: setup_venv.sh failed (exit $?; 124 = timed out)"; return 1; }
  # shellcheck source=../sim_bridge/env.sh
  source "$RZ_REPO/sim_bridge/env.sh"
  command -v cargo >/dev/null || { rz_say "ERROR: cargo not found (install Rust 1.95+ via rustup)"; return 1; }
  export RZ_CACHE="${RZ_CACHE:-$HOME/.cache/robustzero}"
  export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$RZ_CACHE/target}"
  rz_say "cargo build -p rz_node (limit ${build_limit} s; the first build takes minutes)"
  (cd "$RZ_REPO" && timeout --kill-after=10 "$build_limit" cargo build -q -p rz_node --bins) >&2 || {
    rz_say "ERROR: cargo build failed (exit $?)"; return 1; }
  RZ_BIN="$CARGO_TARGET_DIR/debug"
  export RZ_BIN
}

# The secure build writes the same target/debug/<bin> paths as the plain one, so each binary is
# copied out (to a temp name, checked to hold RustDDS's security plugins, then renamed: running
# copies are untouched) before a concurrent plain build can replace it; target/debug is then
# rebuilt plain (fresh artifacts: seconds).
RZ_SECURE_BINS=(rz_agent rz_attacker rz_relay rz_bench_node rz)
rz_setup_secure() {
  rz_setup || return 1
  local build_limit="${RZ_BUILD_LIMIT_S:-3600}" try b ok tmp
  RZ_SECURE_BIN="$CARGO_TARGET_DIR/secure-bin"
  mkdir -p "$RZ_SECURE_BIN"
  for try in 1 2 3; do
    rz_say "cargo build -p rz_node --features secure (limit ${build_limit} s; the first build takes minutes)"
    (cd "$RZ_REPO" && timeout --kill-after=10 "$build_limit" cargo build -q -p rz_node --bins --features secure) >&2 || {
      rz_say "ERROR: cargo build --features secure failed (exit $?; it needs OpenSSL headers: libssl-dev)"; return 1; }
    ok=1
    for b in "${RZ_SECURE_BINS[@]}"; do
      tmp="$RZ_SECURE_BIN/.$b.$$"
      cp "$CARGO_TARGET_DIR/debug/$b" "$tmp"
      if grep -q -a "DDS:Auth:PKI-DH" "$tmp"; then mv -f "$tmp" "$RZ_SECURE_BIN/$b"; else rm -f "$tmp"; ok=0; fi
    done
    [ "$ok" = 1 ] && break
    rz_say "a concurrent plain build replaced the secure binaries; building again ($try/3)"
  done
  [ "$ok" = 1 ] || { rz_say "ERROR: could not secure-build the nodes"; return 1; }
  (cd "$RZ_REPO" && timeout --kill-after=10 "$build_limit" cargo build -q -p rz_node --bins) >&2 || true
  export RZ_SECURE_BIN
}

rz_secured() {
  local ks="$1" domain="$2"; shift 2
  exec env ROS_DOMAIN_ID="$domain" ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce \
    ROS_SECURITY_KEYSTORE="$ks" "$@"
}

rz_unsecured() {
  exec env -u ROS_SECURITY_ENABLE -u ROS_SECURITY_STRATEGY -u ROS_SECURITY_KEYSTORE \
    -u ROS_SECURITY_ENCLAVE_OVERRIDE "$@"
}

rz_domain() {
  if [ -n "${ROS_DOMAIN_ID:-}" ]; then echo "$ROS_DOMAIN_ID"; else echo $(( 100 + ($$ + RANDOM) % 100 )); fi
}

rz_start() {
  local name="$1"; shift
  "$@" >"$RZ_LOG/$name.out" 2>"$RZ_LOG/$name.err" &
  RZ_PIDS+=("$!")
  RZ_NAMES+=("$name")
  rz_say "started $name (pid $!)"
}

rz_pid() {
  local i
  for i in "${!RZ_NAMES[@]}"; do [ "${RZ_NAMES[$i]}" = "$1" ] && { echo "${RZ_PIDS[$i]}"; return 0; }; done
  return 1
}

rz_stop() {
  local pid grace="${2:-5}" t=0
  pid="$(rz_pid "$1")" || return 0
  kill -0 "$pid" 2>/dev/null || { wait "$pid" 2>/dev/null; return 0; }
  kill -TERM "$pid" 2>/dev/null || true
  while kill -0 "$pid" 2>/dev/null && [ "$t" -lt $(( grace * 10 )) ]; do sleep 0.1; t=$((t + 1)); done
  if kill -0 "$pid" 2>/dev/null; then rz_say "$1 still running: SIGKILL"; kill -KILL "$pid" 2>/dev/null || true; fi
  wait "$pid" 2>/dev/null || true
}

rz_stop_all() {
  local i
  for (( i=${#RZ_NAMES[@]}-1; i>=0; i-- )); do rz_stop "${RZ_NAMES[$i]}" "${1:-5}"; done
}

rz_json() {
  grep -F "\"$2\"" "$RZ_LOG/$1.out" 2>/dev/null | tail -n 1
}
