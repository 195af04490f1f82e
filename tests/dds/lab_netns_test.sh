#!/usr/bin/env bash
# The DDS bridge on a small lab network built from network namespaces (needs
# root; CI runs as root): hosts driver, tracker, server and workstation, each
# a namespace with one veth "lab0" on a Linux bridge (in a fifth, "switch",
# namespace: the host's own network is not touched), addresses from
# 198.18.0.0/15 (the benchmarking range; nothing leaves the namespaces),
# Cyclone with multicast discovery on lab0. It shows:
#   1. shapes (and tracker errors) reach the workstation;
#   2. the driver's link set down: STALE within stale_after_ms (+ a status
#      period), and no new shapes;
#   3. the link up again: shapes resume, nothing restarted;
# and reports the latency, driver write to shape received on the workstation,
# at 100 Hz.
#
#   tests/dds/lab_netns_test.sh BUILD_DIR
#
# Exit 0 pass, 1 fail, 77 skipped (cannot make namespaces, and CI is not set:
# under CI=true that is a failure, said loudly).
set -uo pipefail

BUILD=$(cd "${1:?usage: lab_netns_test.sh BUILD_DIR}" && pwd)
CCRD=$BUILD/server/ccrd
CCR=$BUILD/ccr
DRIVER=$BUILD/client/ccr-sim-driver
TRACKER=$BUILD/client/ccr-sim-tracker
SLOW=1
[[ "${CCR_SANITIZER_BUILD:-}" == 1 ]] && SLOW=3
TAG="ccrl$$"
HOSTS=(driver tracker server workstation)
DOMAIN=150
WORK=$(mktemp -d)
PIDS=()

ns() { echo "$TAG-$1"; }
spawn_in() {  # spawn_in HOST OUT ERR COMMAND...: in the background, its pid in PIDS
  local host=$1 out=$2 err=$3
  shift 3
  # ip netns exec execs the command itself: $! is the command's pid, so
  # cleanup's kill reaches it (a function in the background would add a subshell).
  ip netns exec "$(ns "$host")" "$@" >"$out" 2>"$err" &
  PIDS+=($!)
}

cleanup() {
  for pid in "${PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null; done
  sleep 0.3
  for pid in "${PIDS[@]}"; do kill -KILL "$pid" 2>/dev/null; done
  for host in "${HOSTS[@]}" switch; do ip netns del "$(ns "$host")" 2>/dev/null; done
  if [[ "${KEEP_WORK:-0}" == 1 ]]; then echo "lab: work files kept in $WORK"; else rm -rf "$WORK"; fi
}
trap cleanup EXIT

fail() {
  echo "lab: FAIL: $*"
  for f in "$WORK"/*.err; do
    echo "--- $(basename "$f")"
    tail -20 "$f"
  done
  exit 1
}

cannot() {
  echo "lab: CANNOT BUILD THE NAMESPACE LAB: $*"
  if [[ "${CI:-}" == true ]]; then
    echo "lab: CI=true, so this is a failure, not a skip"
    exit 1
  fi
  echo "lab: skipped (run as root to test on the namespace lab)"
  exit 77
}

# ---- the lab --------------------------------------------------------------
((EUID == 0)) || cannot "not root"
command -v ip >/dev/null || cannot "no ip command (iproute2)"
ip netns add "$(ns switch)" 2>"$WORK/netns.err" || cannot "ip netns add: $(cat "$WORK/netns.err")"
ip -n "$(ns switch)" link add br0 type bridge || cannot "no Linux bridge"
ip -n "$(ns switch)" link set br0 up
ip -n "$(ns switch)" link set lo up
address=1
for host in "${HOSTS[@]}"; do
  ip netns add "$(ns "$host")" || cannot "ip netns add $host"
  ip -n "$(ns switch)" link add "p-$host" type veth peer name lab0 netns "$(ns "$host")" ||
    cannot "veth for $host"
  ip -n "$(ns switch)" link set "p-$host" master br0 up
  ip -n "$(ns "$host")" link set lo up
  ip -n "$(ns "$host")" addr add "198.18.0.$address/24" dev lab0
  ip -n "$(ns "$host")" link set lab0 up
  # Multicast (Cyclone's discovery) leaves through lab0.
  ip -n "$(ns "$host")" route add 224.0.0.0/4 dev lab0
  address=$((address + 1))
done

cat >"$WORK/cyclonedds-lab.xml" <<'EOF'
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lab0" multicast="true"/></Interfaces>
      <AllowMulticast>true</AllowMulticast>
    </General>
    <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex></Discovery>
  </Domain>
</CycloneDDS>
EOF
export CYCLONEDDS_URI=file://$WORK/cyclonedds-lab.xml
cat >"$WORK/ccrd.json" <<'EOF'
{"dds": {"stale_after_ms": 500, "systems": [{"system": "default",
  "sensors": [{"sensor_id": "tip", "robot": "operative"}]}]}}
EOF

# ---- the hosts --------------------------------------------------------------
spawn_in server "$WORK/ccrd.out" "$WORK/ccrd.err" "$CCRD" --dds --dds-domain $DOMAIN --config "$WORK/ccrd.json" \
  --listen 127.0.0.1:0 --metrics-listen "" --ready-file "$WORK/ready"
for _ in $(seq 600); do [[ -f "$WORK/ready" ]] && break; sleep 0.05; done
[[ -f "$WORK/ready" ]] || fail "ccrd did not start in the server namespace"
spawn_in workstation "$WORK/shapes.jsonl" "$WORK/echo-shapes.err" "$CCR" dds-echo --dds-domain $DOMAIN \
  --topic shape --brief --timeout-s 300
spawn_in workstation "$WORK/status.jsonl" "$WORK/echo-status.err" "$CCR" dds-echo --dds-domain $DOMAIN \
  --topic status --timeout-s 300
spawn_in workstation "$WORK/errors.jsonl" "$WORK/echo-errors.err" "$CCR" dds-echo --dds-domain $DOMAIN \
  --topic error --timeout-s 300
spawn_in driver "$WORK/driver.out" "$WORK/driver.err" "$DRIVER" --dds-domain $DOMAIN --rate-hz 100 --duration-s 0
spawn_in tracker "$WORK/tracker.out" "$WORK/tracker.err" "$TRACKER" --dds-domain $DOMAIN --sensor-id tip \
  --perturb-mm 0.5,0,0 --noise-mm 0.05 --duration-s 0

# count FILE: lines so far
count() { wc -l <"$1" 2>/dev/null || echo 0; }
wait_for() {  # wait_for SECONDS COMMAND...: true once the command is
  local until=$((SECONDS + $1 * SLOW))
  shift
  until "$@"; do
    ((SECONDS < until)) || return 1
    sleep 0.1
  done
}
has_shapes() { (($(count "$WORK/shapes.jsonl") >= $1)); }
last_state_is() { tail -1 "$WORK/status.jsonl" 2>/dev/null | grep -q "\"state\":\"$1\""; }

# 1. shapes and errors reach the workstation.
wait_for 30 has_shapes 200 || fail "no shapes on the workstation"
wait_for 20 bash -c "(( \$(wc -l <'$WORK/errors.jsonl') >= 10 ))" || fail "no tracker errors on the workstation"
echo "lab: shapes and tracker errors reach the workstation across the lab bridge"

# The latency at 100 Hz, driver write to shape received, over 3 s of the stream.
sleep 3
python3 - "$WORK/shapes.jsonl" <<'PY' || fail "latency figures"
import json, sys
lat = []
for line in open(sys.argv[1]).readlines()[-300:]:
    try:
        s = json.loads(line)
    except ValueError:
        continue
    lat.append((s["received_ns"] - s["actuation_timestamp_ns"]) / 1000.0)
lat.sort()
q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))]
print(f"lab: 100 Hz, driver write to shape on the workstation, {len(lat)} shapes: "
      f"p50 {q(0.5):.0f} us, p99 {q(0.99):.0f} us, max {lat[-1]:.0f} us")
PY

# 2. The driver's link down: STALE within the deadline, no new shapes.
last_state_is RUNNING || fail "not RUNNING before the link went down"
down_at=$(date +%s%N)
ip -n "$(ns driver)" link set lab0 down
wait_for 5 last_state_is STALE || fail "no STALE after the driver's link went down"
stale_line=$(grep -m1 '"state":"STALE"' "$WORK/status.jsonl")
stale_at=$(sed 's/.*"received_ns":\([0-9]*\).*/\1/' <<<"$stale_line")
stale_ms=$(((stale_at - down_at) / 1000000))
echo "lab: STALE on the workstation $stale_ms ms after the driver's link went down"
((stale_ms <= 1500 * SLOW)) || fail "STALE took $stale_ms ms (stale_after_ms 500 + a 250 ms status period)"
sleep 0.3
shapes_at_stale=$(count "$WORK/shapes.jsonl")
sleep 1.5
(($(count "$WORK/shapes.jsonl") == shapes_at_stale)) || fail "shapes kept coming while STALE"
last_state_is STALE || fail "not STALE any more with the link still down"
echo "lab: no shapes while STALE"

# 3. The link up again: shapes resume, nothing restarted.
ip -n "$(ns driver)" link set lab0 up
ip -n "$(ns driver)" route add 224.0.0.0/4 dev lab0 2>/dev/null
wait_for 20 has_shapes $((shapes_at_stale + 100)) || fail "shapes did not resume after the link came back"
wait_for 5 last_state_is RUNNING || fail "not RUNNING again"
for pid in "${PIDS[@]}"; do kill -0 "$pid" 2>/dev/null || fail "a process (pid $pid) died on the way"; done
echo "lab: link up again: RUNNING, shapes resumed, no restart"
echo "lab: PASS"
exit 0
