#!/usr/bin/env bash
# Replicas across hosts: a small lab in network namespaces that this test
# makes itself and removes again. A client host and three server hosts on one
# switch (a Linux bridge in a namespace of its own, so the machine's own
# network is never touched), addresses from 198.18.0.0/15 (the benchmarking
# range; nothing leaves the namespaces). The client's hosts file resolves one
# name, ccrd.lab, to all three servers. Shown:
#   1. `ccr-load --server dns:///ccrd.lab:50051` spreads its calls over the
#      three replicas (round_robin over every address of the name);
#   2. SIGKILL of one replica during a load run fails no request;
#   3. by-id requests through the name fail none either, with a replica that
#      never saw the registration and one restarted during the run.
# Needs root (ip netns). Without it the test says so and exits 77 (ctest
# SKIP_RETURN_CODE), except under CI=true, where it fails instead.
#
#   netns_replicas_test.sh BUILD_DIR SOURCE_DIR WORK_DIR
set -euo pipefail
BUILD=$1 SOURCE=$2 WORK=$3
CCRD=$BUILD/server/ccrd
LOAD=$BUILD/client/ccr-load
CASE=$SOURCE/tests/data/paper-supportive.json

cannot() {
  echo "netns replicas test: CANNOT RUN: $*" >&2
  if [[ "${CI:-}" == true ]]; then exit 1; fi
  exit 77
}
((EUID == 0)) || cannot "needs root for ip netns (run as root, as CI does)"
command -v ip >/dev/null || cannot "ip (iproute2) not found"

# Names unique to this run, so parallel or left-over runs never collide.
tag=ccrt$$
switch=${tag}sw
client=${tag}cl
servers=("${tag}s1" "${tag}s2" "${tag}s3")
client_address=198.18.0.10
server_addresses=(198.18.0.11 198.18.0.12 198.18.0.13)
pids=()

cleanup() {
  for pid in "${pids[@]}"; do
    kill -9 "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  for ns in "$client" "${servers[@]}" "$switch"; do ip netns del "$ns" 2>/dev/null || true; done
  rm -rf "/etc/netns/$client"
}
trap cleanup EXIT

rm -rf "$WORK"
mkdir -p "$WORK"

ip netns add "$switch" || cannot "ip netns add failed"
ip -n "$switch" link add br0 type bridge
ip -n "$switch" link set br0 up
# host NS ADDRESS: a namespace with its own lo and one veth port on the switch.
host() {
  local ns=$1 address=$2
  ip netns add "$ns"
  ip -n "$ns" link set lo up
  # Both ends are made directly in their namespaces: neither ever exists in
  # the machine's own.
  ip link add eth0 netns "$ns" type veth peer name "p-$ns" netns "$switch"
  ip -n "$switch" link set "p-$ns" master br0 up
  ip -n "$ns" addr add "$address/24" dev eth0
  ip -n "$ns" link set eth0 up
}
host "$client" "$client_address"
for i in 0 1 2; do host "${servers[$i]}" "${server_addresses[$i]}"; done

# One name, three addresses, in the client's /etc/hosts (ip netns exec
# bind-mounts /etc/netns/NAME/hosts over /etc/hosts).
mkdir -p "/etc/netns/$client"
{
  echo "127.0.0.1 localhost"
  for a in "${server_addresses[@]}"; do echo "$a ccrd.lab"; done
} >"/etc/netns/$client/hosts"

for i in 0 1 2; do
  address=${server_addresses[$i]}
  ip netns exec "${servers[$i]}" "$CCRD" --listen "$address:50051" --metrics-listen "$address:9464" \
    --ready-file "$WORK/ready$i" 2>"$WORK/ccrd$i.log" &
  pids+=($!)
done
for i in 0 1 2; do
  for _ in $(seq 1 600); do
    [[ -s "$WORK/ready$i" ]] && break
    kill -0 "${pids[$i]}" 2>/dev/null || { cat "$WORK/ccrd$i.log" >&2; echo "ccrd $i exited" >&2; exit 1; }
    sleep 0.1
  done
  [[ -s "$WORK/ready$i" ]] || { echo "ccrd $i did not start" >&2; exit 1; }
done

# Solve calls answered OK by the replica at ADDRESS, read from the client host.
answered() {
  ip netns exec "$client" python3 - "$1" <<'PY'
import re, sys, urllib.request
text = urllib.request.urlopen(f"http://{sys.argv[1]}:9464/metrics", timeout=5).read().decode()
print(sum(int(float(v)) for labels, v in re.findall(r'ccrd_requests_total\{([^}]*)\} (\S+)', text)
          if 'rpc="Solve"' in labels and 'code="OK"' in labels))
PY
}

load() {  # load DURATION_S OUT
  ip netns exec "$client" "$LOAD" --server dns:///ccrd.lab:50051 --case "$CASE" --duration-s "$1" \
    --warmup-s 0 --concurrency 6 >"$2" 2>"$2.err"
}
errors_of() { sed -n 's/.*"errors": \([0-9]*\).*/\1/p' "$1"; }

# 1. The spread.
load 2 "$WORK/spread.json" || { cat "$WORK/spread.json" "$WORK/spread.json.err" >&2; exit 1; }
[[ "$(errors_of "$WORK/spread.json")" == 0 ]] || { cat "$WORK/spread.json" >&2; exit 1; }
counts=()
total=0
for a in "${server_addresses[@]}"; do
  n=$(answered "$a")
  counts+=("$n")
  total=$((total + n))
done
echo "spread over dns:///ccrd.lab:50051: ${counts[*]} (total $total)"
((total > 100)) || { echo "too few calls answered: $total" >&2; exit 1; }
for i in 0 1 2; do
  ((counts[i] * 4 > total)) || { echo "replica $i answered ${counts[$i]} of $total: not spread" >&2; exit 1; }
done

# 2. SIGKILL of one replica in the middle of a load run.
load 8 "$WORK/kill.json" &
load_pid=$!
sleep 3
kill -9 "${pids[1]}"
wait "${pids[1]}" 2>/dev/null || true
at_kill=$(($(answered "${server_addresses[0]}") + $(answered "${server_addresses[2]}")))
wait "$load_pid" || { cat "$WORK/kill.json" "$WORK/kill.json.err" >&2; echo "load run failed" >&2; exit 1; }
after=$(($(answered "${server_addresses[0]}") + $(answered "${server_addresses[2]}")))
errors=$(errors_of "$WORK/kill.json")
echo "kill -9 of replica 1 during the run: $(cut -c1-160 "$WORK/kill.json")"
[[ "$errors" == 0 ]] || { echo "$errors requests failed" >&2; exit 1; }
((after > at_kill + 100)) || { echo "the survivors did not carry on: $at_kill -> $after" >&2; exit 1; }

# 3. By id through the same name: ccr-load registers its system once through
#    dns:///ccrd.lab and then sends only the id and the actuation. Replica 1
#    comes back empty, and replica 2 is killed and started again empty during
#    the run: a replica without the registration answers NOT_FOUND and the
#    client sends the request again with the registration attached.
start_replica() {  # start_replica I: replica I again, with nothing registered
  local i=$1 address=${server_addresses[$1]}
  rm -f "$WORK/ready$i"
  ip netns exec "${servers[$i]}" "$CCRD" --listen "$address:50051" --metrics-listen "$address:9464" \
    --ready-file "$WORK/ready$i" 2>>"$WORK/ccrd$i.log" &
  pids[i]=$!
  for _ in $(seq 1 600); do
    [[ -s "$WORK/ready$i" ]] && return 0
    kill -0 "${pids[$i]}" 2>/dev/null || break
    sleep 0.1
  done
  cat "$WORK/ccrd$i.log" >&2
  echo "ccrd $i did not start again" >&2
  exit 1
}
start_replica 1
ip netns exec "$client" "$LOAD" --server dns:///ccrd.lab:50051 --case "$CASE" --by-id --duration-s 10 \
  --warmup-s 0 --concurrency 6 >"$WORK/by-id.json" 2>"$WORK/by-id.json.err" &
load_pid=$!
sleep 3
kill -9 "${pids[2]}"
wait "${pids[2]}" 2>/dev/null || true
start_replica 2
wait "$load_pid" || { cat "$WORK/by-id.json" "$WORK/by-id.json.err" >&2; echo "by-id load run failed" >&2; exit 1; }
errors=$(errors_of "$WORK/by-id.json")
echo "by id, replica 1 empty and replica 2 restarted during the run: $(cut -c1-160 "$WORK/by-id.json")"
[[ "$errors" == 0 ]] || { echo "$errors by-id requests failed" >&2; exit 1; }
for i in 1 2; do
  n=$(answered "${server_addresses[$i]}")
  ((n > 0)) || { echo "replica $i, started without the registration, answered no by-id call" >&2; exit 1; }
done
echo "netns replicas test: PASS"
