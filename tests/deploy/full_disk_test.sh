#!/usr/bin/env bash
# A full disk under the cache file. In a mount namespace of its own (so the
# machine's mounts are never touched) a small tmpfs holds ccrd's cache file:
#   1. a first ccrd fills its cache under load and saves it on SIGTERM;
#   2. the rest of the disk is filled; a second ccrd loads the file, caches
#      more under load, and on SIGTERM cannot save: it says so, exits 0, and
#      leaves the old file byte for byte as it was, with no temporary file;
#   3. a third ccrd, with the disk full still, loads the old file's entries.
# Needs root (unshare, mount). Without it: exit 77 (a skip), but a failure
# under CI=true.
#
#   full_disk_test.sh BUILD_DIR SOURCE_DIR WORK_DIR
set -euo pipefail
BUILD=$1 SOURCE=$2 WORK=$3

cannot() {
  echo "full disk test: CANNOT RUN: $*" >&2
  if [[ "${CI:-}" == true ]]; then exit 1; fi
  exit 77
}
((EUID == 0)) || cannot "needs root (unshare --mount, mount -t tmpfs)"

if [[ "${CCR_FULL_DISK_INSIDE:-}" != 1 ]]; then
  rm -rf "$WORK"
  mkdir -p "$WORK"
  unshare --mount --propagation private true 2>/dev/null || cannot "unshare --mount failed"
  exec env CCR_FULL_DISK_INSIDE=1 unshare --mount --propagation private bash "$0" "$@"
fi

DISK=$WORK/disk
CACHE=$DISK/warm-cache.bin
CCRD=$BUILD/server/ccrd
LOAD=$BUILD/client/ccr-load
CASE=$SOURCE/tests/data/paper-supportive.json
mkdir -p "$DISK"
mount -t tmpfs -o size=8m ccr-full-disk-test "$DISK"

fail() { echo "full disk test: $*" >&2; exit 1; }

run() {  # run NAME PERTURB_MM: ccrd on the tmpfs cache, a 1 s load, SIGTERM
  local name=$1 perturb=$2
  rm -f "$WORK/$name.ready"
  "$CCRD" --listen 127.0.0.1:0 --metrics-listen "" --cache-file "$CACHE" --ready-file "$WORK/$name.ready" \
    2>"$WORK/$name.log" &
  local pid=$!
  for _ in $(seq 1 600); do
    [[ -s "$WORK/$name.ready" ]] && break
    kill -0 "$pid" 2>/dev/null || { cat "$WORK/$name.log" >&2; fail "$name: ccrd exited at start"; }
    sleep 0.1
  done
  local port
  port=$(cut -d' ' -f1 "$WORK/$name.ready")
  "$LOAD" --server "127.0.0.1:$port" --case "$CASE" --duration-s 1 --warmup-s 0 --concurrency 2 \
    --perturb-mm "$perturb" >"$WORK/$name.load.json" || { cat "$WORK/$name.load.json" >&2; fail "$name: load failed"; }
  kill -TERM "$pid"
  local status=0
  wait "$pid" || status=$?
  ((status == 0)) || { cat "$WORK/$name.log" >&2; fail "$name: ccrd exited $status on SIGTERM"; }
}
entries() { sed -n "s/.*warm-start cache: \([0-9]*\) entries $2.*/\1/p" "$WORK/$1.log"; }

# 1. A cache file on the small disk.
run first 0.5
saved=$(entries first "saved to")
[[ -n "$saved" && "$saved" -gt 0 ]] || { cat "$WORK/first.log" >&2; fail "first: nothing saved"; }
before=$(sha256sum "$CACHE" | cut -d' ' -f1)

# 2. The disk full; a run that caches more and cannot save it.
dd if=/dev/zero of="$DISK/filler" bs=64k 2>/dev/null || true
[[ "$(df --output=avail "$DISK" | tail -1 | tr -d ' ')" -eq 0 ]] || fail "the disk is not full"
run second 2.0
[[ "$(entries second from)" == "$saved" ]] || { cat "$WORK/second.log" >&2; fail "second: did not load $saved entries"; }
grep -q "warm-start cache not saved: .*No space left on device" "$WORK/second.log" ||
  { cat "$WORK/second.log" >&2; fail "second: no clear message about the full disk"; }
[[ "$(sha256sum "$CACHE" | cut -d' ' -f1)" == "$before" ]] || fail "the old cache file was changed"
leftovers=$(find "$DISK" -name 'warm-cache.bin.tmp*' | wc -l)
((leftovers == 0)) || fail "$leftovers temporary file(s) left on the disk"

# 3. Still full: the old file loads as it was.
run third 0.5
[[ "$(entries third from)" == "$saved" ]] || { cat "$WORK/third.log" >&2; fail "third: did not load $saved entries"; }
echo "full disk test: PASS ($saved entries kept; second run: $(grep -o 'not saved: .*' "$WORK/second.log"))"
