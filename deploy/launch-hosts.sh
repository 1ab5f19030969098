#!/usr/bin/env bash
# Start one host's share of a multi-host supcov run (docs/architecture.md §8), all as clients of one router.
#
#   deploy/launch-hosts.sh ROLE... -- SCENARIO RUN_ID ROUTER
#   ROLE: router | world | record:FILE | supervisor:TEAM | agent:TEAM:INDEX
#
# e.g. on the base station:  deploy/launch-hosts.sh router world record:lab1.mcap supervisor:t0 -- default lab1 tcp/192.0.2.10:7447
#      on robot 2:           deploy/launch-hosts.sh agent:t0:2 -- default lab1 tcp/192.0.2.10:7447
# Every host must use the same scenario file, run id and seed. Ctrl-C stops this host's processes.
set -euo pipefail
roles=()
while [[ $# -gt 0 && "$1" != "--" ]]; do roles+=("$1"); shift; done
[[ "${1:-}" == "--" && $# -eq 4 ]] || { echo "usage: $0 ROLE... -- SCENARIO RUN_ID ROUTER" >&2; exit 2; }
scenario=$2 run_id=$3 router=$4
host=${router#*/}
common=("$scenario" --run-id "$run_id" --connect "$router")
pids=()
trap 'kill -INT "${pids[@]}" 2>/dev/null; wait' INT TERM
for role in "${roles[@]}"; do
  IFS=: read -r kind a b <<<"$role"
  case $kind in
    router) supcov router --listen "tcp/$host" & ;;
    world) supcov world "${common[@]}" --expect-recorder & ;;
    record) supcov record "${common[@]}" --out "$a" & ;;
    supervisor) supcov supervisor "${common[@]}" --team "$a" --expect-recorder & ;;
    agent) supcov agent "${common[@]}" --team "$a" --agent "$b" & ;;
    *) echo "unknown role $role" >&2; exit 2 ;;
  esac
  pids+=($!)
done
wait
