#!/usr/bin/env bash
# Starts the orchestrator and N agent processes by hand, one log file per process, to watch
# the real deployment: scripts/launch.sh N SCENARIO [PORT] [KEYS]
#
#   N         number of agent processes to start (ids 0..N-1; the scenario's agents are
#             expected, so N is normally the scenario's agent count)
#   SCENARIO  scenario file, e.g. scenarios/jamming-50.toml
#   PORT      port of the router on 127.0.0.1 (default 7447)
#   KEYS      a secure mission with the credentials in this directory (QUIC with mutual
#             TLS, the router's access policy); written with `orchestrator keys` first if
#             the directory does not exist
#
# The orchestrator flies the whole mission on its lockstep clock (failures by a `fail`
# command, since it did not start the agents); results.json, timings.json, run.json, the
# figures and one log per process go to out/launch/. Every process started here is stopped
# on exit and Ctrl-C. Builds the release binaries first.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ $# -lt 2 ]; then
    sed -n '2,16p' "$0"
    exit 2
fi
n="$1"
scenario="$2"
port="${3:-7447}"
keys="${4:-}"
endpoint="tcp/127.0.0.1:${port}"
out="out/launch"
mkdir -p "$out/logs"

cargo build --release -p orchestrator -p swarm-agent-net

secure=()
if [ -n "$keys" ]; then
    if [ ! -d "$keys" ]; then
        ./target/release/orchestrator keys "$scenario" --out "$keys"
    fi
    secure=(--secure "$keys")
fi

pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
}
trap cleanup EXIT INT TERM

./target/release/orchestrator run "$scenario" --listen "$endpoint" "${secure[@]}" --out "$out" \
    >"$out/logs/orchestrator.log" 2>&1 &
orchestrator=$!
pids+=("$orchestrator")
for ((i = 0; i < n; i++)); do
    ./target/release/agent --id "$i" --connect "$endpoint" "${secure[@]}" \
        >"$out/logs/agent-$i.log" 2>&1 &
    pids+=("$!")
done
echo "orchestrator (pid $orchestrator) and $n agents on $endpoint${keys:+ (secure, credentials in $keys)}; logs in $out/logs/"
status=0
wait "$orchestrator" || status=$?
tail -n 1 "$out/logs/orchestrator.log"
exit "$status"
