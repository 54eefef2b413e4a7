# Sourced by the scripts that start ratslam-server themselves: `wait_for_server LOG` prints
# the address the server says it listens on once the line is in LOG (10 s at most), and
# fails, printing the log, when it is not.
wait_for_server() {
  local addr=""
  for _ in $(seq 100); do
    addr=$(sed -n 's/^listening on //p' "$1" 2>/dev/null || true)
    [ -n "$addr" ] && { echo "$addr"; return 0; }
    sleep 0.1
  done
  cat "$1" >&2
  return 1
}
