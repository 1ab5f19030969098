#!/usr/bin/env bash
# Start one host's share of a multi-host supcov run; every process is a client of one router.
#
#   deploy/launch-hosts.sh ROLE... -- SCENARIO RUN_ID [ROUTER [NODE_OPTION...]]
#
#   ROLE         router | world | record:FILE | supervisor:TEAM | agent:TEAM:INDEX
#   ROUTER       the router's endpoint, e.g. tcp/192.0.2.10:7447 (the router listens on it, the others
#                connect to it); omitted or "-": the addresses in the two config files below
#   NODE_OPTION  passed to every role but the router, e.g. --seed 3 --time-mode realtime --speed 2
#
# e.g. on the base station:  deploy/launch-hosts.sh router world record:lab1.mcap supervisor:t0 -- default lab1 tcp/192.0.2.10:7447
#      on robot 2:           deploy/launch-hosts.sh agent:t0:2 -- default lab1 tcp/192.0.2.10:7447
#
# The router role reads $SUPCOV_ROUTER_CONFIG (default: zenoh/router.json5 beside this script), every
# other role $SUPCOV_CLIENT_CONFIG (default: zenoh/client.json5); ROUTER, when given, overrides their
# endpoints; $SUPCOV_ROUTER_OPTS are extra options of `supcov router`. $SUPCOV is the command to run
# (default: supcov). The world and the supervisors wait for
# the recorder (--expect-recorder). Every host must use the same scenario file, run id and seed.
# Hosts and roles may start in any order: each role waits for the router up to --startup-timeout.
#
# This host's roles other than the router run to the end of the run; the script then stops its router
# and exits 0. When one of them fails, it stops the others and exits with that role's status. Ctrl-C
# or SIGTERM stops every role of this host (SIGTERM, then SIGKILL after 10 s) and exits 130.
set -euo pipefail
set -m  # each role in a process group of its own: a terminal's Ctrl-C reaches this script only, once
usage() { echo "usage: $0 ROLE... -- SCENARIO RUN_ID [ROUTER [NODE_OPTION...]]" >&2; exit 2; }

here=$(cd "$(dirname "$0")" && pwd)
router_conf=${SUPCOV_ROUTER_CONFIG:-$here/zenoh/router.json5}
client_conf=${SUPCOV_CLIENT_CONFIG:-$here/zenoh/client.json5}
read -ra supcov <<<"${SUPCOV:-supcov}"
read -ra router_opts <<<"${SUPCOV_ROUTER_OPTS:-}"

roles=()
while [[ $# -gt 0 && "$1" != "--" ]]; do roles+=("$1"); shift; done
[[ "${1:-}" == "--" && $# -ge 3 && ${#roles[@]} -gt 0 ]] || usage
scenario=$2 run_id=$3
router=${4:--}
node_opts=("${@:5}")
[[ "$router" == - ]] && router=""

# Every role's command line, all checked before anything starts.
names=() cmds=()
for role in "${roles[@]}"; do
  IFS=: read -r kind a b extra <<<"$role"
  common=("$scenario" --run-id "$run_id" --config "$client_conf" ${router:+--connect "$router"})
  case "$kind:${a:+1}:${b:+1}:${extra:+1}" in
    router:::) cmd=("${supcov[@]}" router --config "$router_conf" ${router:+--listen "$router"} "${router_opts[@]}") ;;
    world:::) cmd=("${supcov[@]}" world "${common[@]}" --expect-recorder "${node_opts[@]}") ;;
    record:1::) cmd=("${supcov[@]}" record "${common[@]}" --output "$a" "${node_opts[@]}") ;;
    supervisor:1::) cmd=("${supcov[@]}" supervisor "${common[@]}" --team "$a" --expect-recorder "${node_opts[@]}") ;;
    agent:1:1:) cmd=("${supcov[@]}" agent "${common[@]}" --team "$a" --agent "$b" "${node_opts[@]}") ;;
    *) echo "$0: unknown role '$role' (router | world | record:FILE | supervisor:TEAM | agent:TEAM:INDEX)" >&2
       exit 2 ;;
  esac
  names+=("$role")
  cmds+=("$(printf '%q ' "${cmd[@]}")")
done

declare -A role_of=()
workers=() router_pid=""

stop_all() {  # SIGTERM (a role's clean stop, as SIGINT) to every role still running, SIGKILL after 10 s
  local pids=("${workers[@]}" ${router_pid:+"$router_pid"}) p i alive
  ((${#pids[@]})) || return 0
  kill -TERM "${pids[@]}" 2>/dev/null || true
  for ((i = 0; i < 100; i++)); do
    alive=0
    for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    ((alive)) || break
    sleep 0.1
  done
  ((alive)) && kill -KILL "${pids[@]}" 2>/dev/null
  wait 2>/dev/null || true
}
trap 'echo "launch-hosts: stopping this host'"'"'s roles" >&2; stop_all; exit 130' INT TERM

for i in "${!names[@]}"; do
  eval "exec ${cmds[$i]}" &  # exec: the pid signalled below is the role's own
  role_of[$!]=${names[$i]}
  if [[ "${names[$i]}" == router ]]; then router_pid=$!; else workers+=($!); fi
done

if ((${#workers[@]} == 0)); then  # a router host: serve until stopped
  rc=0; wait "$router_pid" || rc=$?
  exit "$rc"
fi

status=0
while ((${#workers[@]})); do
  finished="" rc=0
  wait -n -p finished "${workers[@]}" || rc=$?
  [[ -n "$finished" ]] || continue
  left=()
  for p in "${workers[@]}"; do [[ "$p" == "$finished" ]] || left+=("$p"); done
  workers=("${left[@]}")
  if ((rc != 0)); then
    echo "launch-hosts: ${role_of[$finished]} exited with status $rc; stopping this host's other roles" >&2
    status=$rc
    break
  fi
done
stop_all  # the router (its clients are done) and, after a failure, whatever still runs
exit "$status"
