#!/usr/bin/env bash
# The systemd unit as an install writes it (deploy/ccrd.service.in and the lab's
# files, deploy/cmake/service.cmake), from `cmake --install --prefix /opt/ccr`
# (into DESTDIR=WORK/root, seen at /opt in a private mount namespace, so the
# machine's /opt is not touched), checked without a running systemd:
#   - the unit's ExecStart and EnvironmentFile are the prefix's, ccrd.env,
#     ccrd.json and the Cyclone file are in PREFIX/etc/ccr, and every path they
#     name is an installed file;
#   - `systemd-analyze verify` accepts the installed unit, printing nothing;
#   - `systemd-analyze security --offline=yes` rates its exposure at most 2.0;
#   - the hardening and restart settings a lab server needs are there;
#   - every flag the unit and ccrd.env pass is one of ccrd's (`ccrd --help`),
#     and the installed ccrd starts with exactly the unit's command line (the
#     ports moved to free loopback ones, %S to a directory here) and stops
#     cleanly on SIGTERM, its cache saved in the state directory;
#   - a second install keeps a lab's edit of ccrd.env (its version goes beside
#     it as ccrd.env.default); a /usr/local install puts the lab's files in /etc/ccr.
#
#   systemd_test.sh BUILD_DIR SOURCE_DIR WORK_DIR
# Exit 77 (skipped) where no mount namespace can be made (not root); a failure under CI=true.
set -euo pipefail
BUILD=$1 SOURCE=$2 WORK=$3
PREFIX=/opt/ccr
ETC=$PREFIX/etc/ccr
UNIT=$PREFIX/share/ccr/systemd/ccrd.service

fail() { echo "systemd test: $*" >&2; exit 1; }

if [[ -z "${CCR_SYSTEMD_TEST_NS:-}" ]]; then
  command -v systemd-analyze >/dev/null || fail "systemd-analyze not found (package systemd)"
  rm -rf "$WORK"
  mkdir -p "$WORK"
  DESTDIR=$WORK/root cmake --install "$BUILD" --prefix "$PREFIX" >"$WORK/install.log"
  if ! unshare -m --propagation private true 2>/dev/null; then
    echo "systemd test: cannot make a mount namespace (unshare -m needs root)" >&2
    [[ "${CI:-}" == true ]] && exit 1
    exit 77
  fi
  exec env CCR_SYSTEMD_TEST_NS=1 unshare -m --propagation private bash "$0" "$@"
fi

# In the namespace: the install's tree at /opt.
mount --bind "$WORK/root/opt" /opt
[[ -x $PREFIX/bin/ccrd ]] || fail "$PREFIX/bin/ccrd is not installed"
for file in "$UNIT" $ETC/ccrd.env $ETC/ccrd.json $ETC/cyclonedds-lab.xml; do
  [[ -f "$file" ]] || fail "not installed: $file"
done
[[ ! -e "$WORK/root/etc" ]] || fail "a --prefix $PREFIX install wrote outside the prefix: $(ls "$WORK/root/etc")"

for setting in "ExecStart=$PREFIX/bin/ccrd --cache-file %S/ccrd/warm-cache.bin \$CCRD_OPTS" \
               "EnvironmentFile=-$ETC/ccrd.env" DynamicUser=yes NoNewPrivileges=yes ProtectSystem=strict \
               StateDirectory=ccrd Restart=on-failure; do
  grep -qxF -- "$setting" "$UNIT" || fail "the installed unit lacks $setting"
done
! grep -n '@[A-Z_]*@' "$UNIT" $ETC/ccrd.env $ETC/ccrd.json || fail "a template variable was left unset"

# Every absolute path the unit, ccrd.env and ccrd.json name (comments included:
# they are what a lab copies) is an installed file, and inside the prefix.
for path in $(grep -ohP '(?<![\w.%-])/[\w./-]+' "$UNIT" $ETC/ccrd.env $ETC/ccrd.json | sed -e 's|^/*|/|' -e 's|[.]*$||' | sort -u); do
  case "$path" in
    /etc/systemd/system/ | /var/lib/ccrd | /var/lib/ccrd/warm-cache.bin) continue ;;  # systemd's: the units, the state directory
  esac
  [[ "$path" == $PREFIX/* ]] || fail "$path is outside the prefix $PREFIX"
  [[ -e "$path" ]] || fail "$path is named but not installed"
done

if ! systemd-analyze verify "$UNIT" >"$WORK/verify.log" 2>&1 || [[ -s "$WORK/verify.log" ]]; then
  cat "$WORK/verify.log" >&2
  fail "systemd-analyze verify rejected or warned about the installed unit"
fi
systemd-analyze security --offline=yes "$UNIT" >"$WORK/security.log" 2>&1 ||
  { cat "$WORK/security.log" >&2; fail "systemd-analyze security failed"; }
score=$(sed -n 's/.*Overall exposure level for ccrd.service: \([0-9.]*\).*/\1/p' "$WORK/security.log")
[[ -n "$score" ]] || { cat "$WORK/security.log" >&2; fail "no exposure score"; }
awk -v s="$score" 'BEGIN { exit !(s <= 2.0) }' || fail "exposure $score is above 2.0"

# The unit's command line: ExecStart with CCRD_OPTS from the environment file.
exec_line=$(sed -n 's/^ExecStart=//p' "$UNIT")
env_flags=$(sed -n 's/^CCRD_OPTS=//p' $ETC/ccrd.env)
[[ -n "$env_flags" ]] || fail "ccrd.env sets no CCRD_OPTS"
command_line=${exec_line//\$CCRD_OPTS/$env_flags}
"$PREFIX/bin/ccrd" --help >"$WORK/help.txt" 2>&1
for flag in $(grep -o -- '--[a-z0-9-]*' <<<"$command_line" | sort -u); do
  grep -q -- "$flag" "$WORK/help.txt" || fail "$flag is not a ccrd flag"
done

state=$WORK/state/ccrd
mkdir -p "$state"
# shellcheck disable=SC2206
args=(${command_line//%S/$WORK/state})
for i in "${!args[@]}"; do
  case "${args[$i]}" in --listen | --metrics-listen) args[$((i + 1))]=127.0.0.1:0 ;; esac
done
[[ "${args[0]}" == "$PREFIX/bin/ccrd" ]] || fail "the command line does not start the installed ccrd: ${args[0]}"
"${args[@]}" --ready-file "$WORK/ready" 2>"$WORK/ccrd.log" &
pid=$!
for _ in $(seq 1 600); do
  [[ -s "$WORK/ready" ]] && break
  kill -0 "$pid" 2>/dev/null || { cat "$WORK/ccrd.log" >&2; fail "ccrd exited at start"; }
  sleep 0.1
done
[[ -s "$WORK/ready" ]] || { kill "$pid"; fail "ccrd did not become ready"; }
kill -TERM "$pid"
wait "$pid" || { cat "$WORK/ccrd.log" >&2; fail "ccrd did not exit 0 on SIGTERM"; }
[[ -f "$state/warm-cache.bin" ]] || fail "no cache file in the state directory after the drain"

# The installed ccrd.json starts the DDS bridge (--dds, as ccrd.env says to add
# it), with its Cyclone file swapped for the loopback one: the lab's names an
# interface this machine need not have.
sed "s|$ETC/cyclonedds-lab.xml|$SOURCE/deploy/cyclonedds-loopback.xml|" $ETC/ccrd.json >"$WORK/ccrd-dds.json"
"$PREFIX/bin/ccrd" --config "$WORK/ccrd-dds.json" --dds --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --ready-file "$WORK/ready-dds" 2>"$WORK/ccrd-dds.log" &
pid=$!
for _ in $(seq 1 600); do
  [[ -s "$WORK/ready-dds" ]] && break
  kill -0 "$pid" 2>/dev/null || { cat "$WORK/ccrd-dds.log" >&2; fail "ccrd --dds with the installed ccrd.json exited at start"; }
  sleep 0.1
done
kill -TERM "$pid"
wait "$pid" || { cat "$WORK/ccrd-dds.log" >&2; fail "ccrd --dds did not exit 0 on SIGTERM"; }
grep -q "DDS bridge on domain 0: default (drivers operative supportive)" "$WORK/ccrd-dds.log" ||
  { cat "$WORK/ccrd-dds.log" >&2; fail "ccrd.json's dds.systems did not map the default system's drivers"; }

# A lab's edit survives the next install; the install's version goes beside it.
echo "# a lab's edit" >>$ETC/ccrd.env
before=$(sha256sum $ETC/ccrd.json)
DESTDIR=$WORK/root cmake --install "$BUILD" --prefix "$PREFIX" >"$WORK/install-again.log"
grep -qx "# a lab's edit" $ETC/ccrd.env || fail "a second install overwrote the edited ccrd.env"
[[ -f $ETC/ccrd.env.default ]] || fail "no ccrd.env.default beside the edited ccrd.env"
[[ "$(sha256sum $ETC/ccrd.json)" == "$before" ]] || fail "a second install changed an unedited ccrd.json"
grep -q "Kept: .*ccrd.env" "$WORK/install-again.log" || fail "the second install did not say it kept ccrd.env"

# /usr/local: the programs under the prefix, the lab's files in /etc/ccr.
DESTDIR=$WORK/usr-local cmake --install "$BUILD" --prefix /usr/local >"$WORK/install-usr-local.log"
[[ -f $WORK/usr-local/etc/ccr/ccrd.json && ! -e $WORK/usr-local/usr/local/etc ]] ||
  fail "a /usr/local install did not put its files into /etc/ccr"
grep -qx "ExecStart=/usr/local/bin/ccrd --cache-file %S/ccrd/warm-cache.bin \$CCRD_OPTS" \
  "$WORK/usr-local/usr/local/share/ccr/systemd/ccrd.service" || fail "a /usr/local install's ExecStart"
grep -q "cyclone_config\": \"/etc/ccr/cyclonedds-lab.xml\"" "$WORK/usr-local/etc/ccr/ccrd.json" ||
  fail "a /usr/local install's ccrd.json does not name /etc/ccr/cyclonedds-lab.xml"
echo "systemd test: PASS (prefix $PREFIX, exposure $score, command line: $command_line)"
