#!/usr/bin/env bash
# The systemd unit (deploy/ccrd.service) and its environment file
# (deploy/ccrd.env), checked without a running systemd:
#   - `systemd-analyze verify` accepts the unit with ExecStart pointed at the
#     built ccrd, printing nothing (no unknown keys, no bad settings);
#   - `systemd-analyze security --offline=yes` rates its exposure at most 2.0;
#   - the hardening and restart settings a lab server needs are there;
#   - every flag the unit and the environment file pass is one of ccrd's
#     (`ccrd --help`), and ccrd starts with exactly that command line (on a
#     free loopback port instead of the file's 50051) and stops cleanly on SIGTERM.
#
#   systemd_test.sh CCRD_BINARY SOURCE_DIR WORK_DIR
set -euo pipefail
CCRD=$1 SOURCE=$2 WORK=$3
UNIT=$SOURCE/deploy/ccrd.service
ENV_FILE=$SOURCE/deploy/ccrd.env
rm -rf "$WORK"
mkdir -p "$WORK"

fail() { echo "systemd test: $*" >&2; exit 1; }

command -v systemd-analyze >/dev/null || fail "systemd-analyze not found (package systemd)"

# verify: the unit as shipped but for where ccrd is.
sed -e "s|^ExecStart=/usr/local/bin/ccrd|ExecStart=$CCRD|" "$UNIT" >"$WORK/ccrd.service"
grep -q "^ExecStart=$CCRD " "$WORK/ccrd.service" || fail "ExecStart does not start /usr/local/bin/ccrd"
if ! systemd-analyze verify "$WORK/ccrd.service" >"$WORK/verify.log" 2>&1 || [[ -s "$WORK/verify.log" ]]; then
  cat "$WORK/verify.log" >&2
  fail "systemd-analyze verify rejected or warned about the unit"
fi

# security: the exposure score (0 = best, 10 = worst).
systemd-analyze security --offline=yes "$WORK/ccrd.service" >"$WORK/security.log" 2>&1 ||
  { cat "$WORK/security.log" >&2; fail "systemd-analyze security failed"; }
score=$(sed -n 's/.*Overall exposure level for ccrd.service: \([0-9.]*\).*/\1/p' "$WORK/security.log")
[[ -n "$score" ]] || { cat "$WORK/security.log" >&2; fail "no exposure score"; }
awk -v s="$score" 'BEGIN { exit !(s <= 2.0) }' || fail "exposure $score is above 2.0"

for setting in DynamicUser=yes NoNewPrivileges=yes ProtectSystem=strict StateDirectory=ccrd \
               Restart=on-failure EnvironmentFile=-/etc/default/ccrd; do
  grep -qx "$setting" "$UNIT" || fail "missing $setting"
done

# The flags: from ExecStart (but $CCRD_OPTS) and the environment file's CCRD_OPTS.
exec_flags=$(sed -n 's/^ExecStart=[^ ]* //p' "$UNIT" | sed 's/\$CCRD_OPTS//')
env_flags=$(sed -n 's/^CCRD_OPTS=//p' "$ENV_FILE")
"$CCRD" --help >"$WORK/help.txt" 2>&1
for flag in $(printf '%s %s\n' "$exec_flags" "$env_flags" | grep -o -- '--[a-z0-9-]*' | sort -u); do
  grep -q -- "$flag" "$WORK/help.txt" || fail "$flag is not a ccrd flag"
done

# Start ccrd with the unit's command line (%S -> a state directory here),
# the ports moved to free ones.
state=$WORK/state/ccrd
mkdir -p "$state"
# shellcheck disable=SC2086
args=($(printf '%s %s' "${exec_flags//%S/$WORK/state}" "$env_flags"))
for i in "${!args[@]}"; do
  case "${args[$i]}" in --listen | --metrics-listen) args[$((i + 1))]=127.0.0.1:0 ;; esac
done
"$CCRD" "${args[@]}" --ready-file "$WORK/ready" 2>"$WORK/ccrd.log" &
pid=$!
for _ in $(seq 1 300); do
  [[ -s "$WORK/ready" ]] && break
  kill -0 "$pid" 2>/dev/null || { cat "$WORK/ccrd.log" >&2; fail "ccrd exited at start"; }
  sleep 0.1
done
[[ -s "$WORK/ready" ]] || { kill "$pid"; fail "ccrd did not become ready"; }
kill -TERM "$pid"
wait "$pid" || { cat "$WORK/ccrd.log" >&2; fail "ccrd did not exit 0 on SIGTERM"; }
[[ -f "$state/warm-cache.bin" ]] || fail "no cache file in the state directory after the drain"
echo "systemd test: PASS (exposure $score, flags: $exec_flags $env_flags)"
