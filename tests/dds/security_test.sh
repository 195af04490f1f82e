#!/usr/bin/env bash
# DDS Security switched on by configuration: ccrd's dds.cyclone_config names a
# Cyclone XML with a <Security> section (Debian's Cyclone ships the
# authentication, access-control and crypto plugins), with throwaway
# certificates made here by openssl: one CA for identities and permissions,
# identities for ccrd, a driver and an observer, a governance document that
# admits no unauthenticated participant and encrypts discovery, liveliness and
# data, and permissions for those three. Shows, on loopback only:
#   1. an unauthenticated driver (no security at all) is not heard: ccrd
#      stays NO_INPUT and counts nothing received;
#   2. a driver with an identity from another CA is not heard either;
#   3. the authenticated driver is: RUNNING, shapes to the authenticated observer.
#
#   tests/dds/security_test.sh BUILD_DIR SOURCE_DIR
#
# Exit 0 pass, 1 fail.
set -uo pipefail

BUILD=$(cd "${1:?usage: security_test.sh BUILD_DIR SOURCE_DIR}" && pwd)
SOURCE=$(cd "${2:?usage: security_test.sh BUILD_DIR SOURCE_DIR}" && pwd)
PLUGINS=/usr/lib/x86_64-linux-gnu/libddsc0debian
DOMAIN=160
SLOW=1
[[ "${CCR_SANITIZER_BUILD:-}" == 1 ]] && SLOW=3
WORK=$(mktemp -d)
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null; done
  sleep 0.2
  for pid in "${PIDS[@]}"; do kill -KILL "$pid" 2>/dev/null; done
  if [[ "${KEEP_WORK:-0}" == 1 ]]; then echo "security: work files kept in $WORK"; else rm -rf "$WORK"; fi
}
trap cleanup EXIT
fail() {
  echo "security: FAIL: $*"
  for f in "$WORK"/*.err; do
    echo "--- $(basename "$f")"
    tail -15 "$f"
  done
  exit 1
}
for lib in auth ac crypto; do
  [[ -f "$PLUGINS/libdds_security_$lib.so" ]] || fail "$PLUGINS/libdds_security_$lib.so missing (libddsc0debian)"
done
cd "$WORK" || exit 1

# ---- throwaway PKI --------------------------------------------------------
quiet() { "$@" >>"$WORK/openssl.log" 2>&1 || fail "$* (see openssl.log)"; }
quiet openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 -subj "/C=NL/O=ccr test/CN=ccr test CA"
quiet openssl req -x509 -newkey rsa:2048 -nodes -keyout rogue-ca.key -out rogue-ca.pem -days 2 \
  -subj "/C=NL/O=rogue/CN=rogue CA"
identity() {  # identity NAME CA
  quiet openssl req -newkey rsa:2048 -nodes -keyout "$1.key" -out "$1.csr" -subj "/C=NL/O=ccr test/CN=$1"
  quiet openssl x509 -req -in "$1.csr" -CA "$2.pem" -CAkey "$2.key" -CAcreateserial -out "$1.pem" -days 2
}
identity ccrd ca
identity driver ca
identity observer ca
identity intruder rogue-ca

cat >governance.xml <<'EOF'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>230</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
grant() {  # grant NAME (intruder gets a grant too: its certificate, not its permissions, must keep it out)
  cat <<EOF
    <grant name="$1">
      <subject_name>CN=$1,O=ccr test,C=NL</subject_name>
      <validity><not_before>2020-01-01T00:00:00</not_before><not_after>2100-01-01T00:00:00</not_after></validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>230</max></id_range></domains>
        <publish><topics><topic>*</topic></topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
EOF
}
{
  echo '<?xml version="1.0" encoding="UTF-8"?>'
  echo '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">'
  echo '  <permissions>'
  grant ccrd
  grant driver
  grant observer
  grant intruder
  echo '  </permissions>'
  echo '</dds>'
} >permissions.xml
quiet openssl smime -sign -in governance.xml -text -out governance.p7s -signer ca.pem -inkey ca.key
quiet openssl smime -sign -in permissions.xml -text -out permissions.p7s -signer ca.pem -inkey ca.key

secure_config() {  # secure_config NAME IDENTITY_CA: the loopback settings plus <Security>
  cat >"$1.xml" <<EOF
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers><Peer address="localhost"/></Peers>
    </Discovery>
    <Security>
      <Authentication>
        <Library path="$PLUGINS/libdds_security_auth.so" initFunction="init_authentication" finalizeFunction="finalize_authentication"/>
        <IdentityCA>file:$WORK/$2.pem</IdentityCA>
        <IdentityCertificate>file:$WORK/$1.pem</IdentityCertificate>
        <PrivateKey>file:$WORK/$1.key</PrivateKey>
      </Authentication>
      <AccessControl>
        <Library path="$PLUGINS/libdds_security_ac.so" initFunction="init_access_control" finalizeFunction="finalize_access_control"/>
        <PermissionsCA>file:$WORK/ca.pem</PermissionsCA>
        <Governance>file:$WORK/governance.p7s</Governance>
        <Permissions>file:$WORK/permissions.p7s</Permissions>
      </AccessControl>
      <Cryptographic>
        <Library path="$PLUGINS/libdds_security_crypto.so" initFunction="init_crypto" finalizeFunction="finalize_crypto"/>
      </Cryptographic>
    </Security>
  </Domain>
</CycloneDDS>
EOF
}
secure_config ccrd ca
secure_config driver ca
secure_config observer ca
secure_config intruder rogue-ca
PLAIN=file://$SOURCE/deploy/cyclonedds-loopback.xml

# ---- ccrd with security from its own config file --------------------------
echo "{\"dds\": {\"cyclone_config\": \"$WORK/ccrd.xml\"}}" >ccrd.json
# CYCLONEDDS_URI (plain) is set too: the config file's dds.cyclone_config must win.
CYCLONEDDS_URI=$PLAIN "$BUILD/server/ccrd" --dds --dds-domain $DOMAIN --config ccrd.json --listen 127.0.0.1:0 \
  --metrics-listen "" --ready-file ready >ccrd.out 2>ccrd.err &
PIDS+=($!)
for _ in $(seq 600); do [[ -f ready ]] && break; sleep 0.05; done
[[ -f ready ]] || fail "ccrd did not start"
CYCLONEDDS_URI=file://$WORK/observer.xml "$BUILD/ccr" dds-echo --dds-domain $DOMAIN --topic status --timeout-s 300 \
  >status.jsonl 2>observer-status.err &
PIDS+=($!)
CYCLONEDDS_URI=file://$WORK/observer.xml "$BUILD/ccr" dds-echo --dds-domain $DOMAIN --topic shape --brief \
  --timeout-s 300 >shapes.jsonl 2>observer-shapes.err &
PIDS+=($!)
wait_for() {
  local until=$((SECONDS + $1 * SLOW))
  shift
  until "$@"; do
    ((SECONDS < until)) || return 1
    sleep 0.1
  done
}
statuses() { [[ -s status.jsonl ]]; }
wait_for 20 statuses || fail "the authenticated observer hears no BridgeStatus"
last() { tail -1 status.jsonl; }

# 1. and 2.: drivers without security, and with a foreign CA's identity.
run_driver() {  # run_driver CONFIG_URI NAME
  CYCLONEDDS_URI=$1 "$BUILD/client/ccr-sim-driver" --dds-domain $DOMAIN --rate-hz 100 --duration-s $((2 * SLOW)) \
    >"$2.out" 2>"$2.err"
}
run_driver "$PLAIN" plain-driver &
plain=$!
run_driver "file://$WORK/intruder.xml" intruder-driver &
intruder=$!
wait "$plain" "$intruder"
sleep 0.5
last | grep -q '"state":"NO_INPUT"' || fail "not NO_INPUT after the unauthenticated drivers: $(last)"
last | grep -q '"received":0,' || fail "ccrd received samples from an unauthenticated driver: $(last)"
[[ ! -s shapes.jsonl ]] || fail "shapes from an unauthenticated driver's samples"
echo "security: an unauthenticated driver and one with a foreign CA's identity are not heard (NO_INPUT, received 0)"

# 3. The authenticated driver is heard.
CYCLONEDDS_URI=file://$WORK/driver.xml "$BUILD/client/ccr-sim-driver" --dds-domain $DOMAIN --rate-hz 100 \
  --duration-s 0 >driver.out 2>driver.err &
PIDS+=($!)
running() { last | grep -q '"state":"RUNNING"'; }
wait_for 30 running || fail "not RUNNING with the authenticated driver: $(last)"
some_shapes() { (($(wc -l <shapes.jsonl) >= 50)); }
wait_for 20 some_shapes || fail "the authenticated observer got no shapes"
echo "security: the authenticated driver is heard: RUNNING, $(wc -l <shapes.jsonl) shapes to the authenticated observer"
echo "security: PASS"
exit 0
