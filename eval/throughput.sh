#!/usr/bin/env bash
# Job throughput of one replica on each store, and of three replicas on PostgreSQL + S3, on
# this machine: `eval/throughput.sh [JOBS] [POINTS] [PIPELINE]` (defaults 24, 30000, smooth).
# Starts PostgreSQL (Debian's binaries, a temp cluster run as `postgres` when root) and
# moto_server (.venv) on loopback; prints one JSON line per set-up.
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS=${1:-24}; POINTS=${2:-30000}; PIPE=${3:-smooth}
BIN=target/release/crease
cargo build --release --quiet --example throughput
export ORT_DYLIB_PATH="$(ls $PWD/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1.* | head -1)"
T=$(mktemp -d /tmp/crease-tp-XXXX); chmod 755 "$T"
PGB=$(ls -d /usr/lib/postgresql/*/bin | sort | tail -1)
as_pg() { if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi; }
mkdir "$T/pg"; [ "$(id -u)" = 0 ] && chown postgres "$T/pg"
as_pg "$PGB/initdb" -D "$T/pg/data" -U crease -A trust --no-sync >/dev/null
as_pg "$PGB/pg_ctl" -D "$T/pg/data" -l "$T/pg/log" -w -o "-p 55432 -k $T/pg -c listen_addresses=127.0.0.1" start >/dev/null
.venv/bin/moto_server -H 127.0.0.1 -p 55433 >/dev/null 2>&1 & MOTO=$!
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
  kill $MOTO 2>/dev/null || true
  as_pg "$PGB/pg_ctl" -D "$T/pg/data" -m fast stop >/dev/null || true
  rm -rf "$T"
}
trap cleanup EXIT
sleep 2
curl -sf -X PUT http://127.0.0.1:55433/farm >/dev/null
export AWS_ENDPOINT=http://127.0.0.1:55433 AWS_ALLOW_HTTP=true AWS_ACCESS_KEY_ID=t AWS_SECRET_ACCESS_KEY=t AWS_REGION=us-east-1
serve() { # NAME PORT WORKERS EXTRA...
  local name=$1 port=$2 workers=$3; shift 3
  $BIN serve --addr 127.0.0.1:$port --data-dir "$T/$name" --workers "$workers" --queue-capacity 1000 --replica-id "$name" "$@" >"$T/$name.out" 2>&1 &
  PIDS+=($!)
  for _ in $(seq 100); do curl -sf http://127.0.0.1:$port/readyz >/dev/null && return; sleep 0.1; done
  echo "$name did not start"; cat "$T/$name.out"; exit 1
}
stop_all() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done; PIDS=(); }
W=$(nproc)
serve sqlite 18101 "$W"
echo "sqlite+files, 1 replica, $W workers: $(target/release/examples/throughput http://127.0.0.1:18101 "$JOBS" "$POINTS" "$PIPE")"
stop_all
as_pg "$PGB/psql" -h 127.0.0.1 -p 55432 -U crease -d postgres -qc "CREATE DATABASE one" 
serve pg1 18111 "$W" --store postgres://crease@127.0.0.1:55432/one --blobs s3://farm/one
echo "postgres+s3, 1 replica, $W workers: $(target/release/examples/throughput http://127.0.0.1:18111 "$JOBS" "$POINTS" "$PIPE")"
stop_all
as_pg "$PGB/psql" -h 127.0.0.1 -p 55432 -U crease -d postgres -qc "CREATE DATABASE three"
for i in 0 1 2; do serve r$i 1812$i 1 --store postgres://crease@127.0.0.1:55432/three --blobs s3://farm/three; done
echo "postgres+s3, 3 replicas, 1 worker each: $(target/release/examples/throughput http://127.0.0.1:18120,http://127.0.0.1:18121,http://127.0.0.1:18122 "$JOBS" "$POINTS" "$PIPE")"
