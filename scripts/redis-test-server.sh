#!/usr/bin/env bash
# Starts / stops a throw-away redis-server on a free loopback port for the
# plan-cache tests (no persistence: --save '' --appendonly no).
#
#   bash scripts/redis-test-server.sh start   # prints: export CAPFARM_TEST_REDIS_URL=redis://127.0.0.1:PORT/0
#   bash scripts/redis-test-server.sh url     # prints the URL of the running server
#   bash scripts/redis-test-server.sh stop
#
# State lives in ${CAPFARM_REDIS_DIR:-target/redis-test} (pid, log, url).
set -euo pipefail
dir="${CAPFARM_REDIS_DIR:-$(cd "$(dirname "$0")/.." && pwd)/target/redis-test}"
mkdir -p "$dir"

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1]); s.close()'
}

case "${1:-}" in
  start)
    if [[ -f "$dir/pid" ]] && kill -0 "$(cat "$dir/pid")" 2>/dev/null; then
      echo "export CAPFARM_TEST_REDIS_URL=$(cat "$dir/url")"; exit 0
    fi
    command -v redis-server >/dev/null || { echo "redis-server not found; install it (apt-get install redis-server)" >&2; exit 1; }
    port="$(free_port)"
    redis-server --port "$port" --bind 127.0.0.1 --save '' --appendonly no \
      --daemonize yes --pidfile "$dir/pid" --logfile "$dir/log" --dir "$dir"
    for _ in $(seq 50); do
      redis-cli -p "$port" ping >/dev/null 2>&1 && break
      sleep 0.1
    done
    redis-cli -p "$port" ping >/dev/null 2>&1 || { echo "redis-server did not come up; see $dir/log" >&2; exit 1; }
    echo "redis://127.0.0.1:$port/0" > "$dir/url"
    echo "export CAPFARM_TEST_REDIS_URL=redis://127.0.0.1:$port/0"
    ;;
  url)
    cat "$dir/url"
    ;;
  stop)
    if [[ -f "$dir/pid" ]]; then
      pid="$(cat "$dir/pid")"
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      rm -f "$dir/pid" "$dir/url"
    fi
    ;;
  *)
    echo "usage: $0 start|url|stop" >&2; exit 2
    ;;
esac
