#!/usr/bin/env bash
# The install test: `cmake --install` of the build tree into a fresh prefix,
# then a separate consumer project (tests/deploy/consumer) configured against
# that prefix alone with find_package(ccr), built, and run on the paper case;
# its tips must equal `ccr solve`'s (the installed ccr program's) to 1e-9 mm.
# The pkg-config file is checked too: it must name the installed headers and
# libraries, and a program compiled with its flags alone must link.
#
#   install_test.sh BUILD_DIR SOURCE_DIR WORK_DIR
set -euo pipefail
BUILD=$1 SOURCE=$2 WORK=$3

rm -rf "$WORK"
mkdir -p "$WORK"
PREFIX=$WORK/prefix
cmake --install "$BUILD" --prefix "$PREFIX" >"$WORK/install.log"

for program in ccrd ccr ccr-load; do
  [[ -x "$PREFIX/bin/$program" ]] || { echo "not installed: bin/$program"; exit 1; }
done
for file in include/ccr/solver.hpp include/ccr/case_io.hpp include/ccr/v1/ccr.pb.h \
            share/ccr/proto/ccr/v1/ccr.proto share/ccr/systemd/ccrd.service; do
  [[ -f "$PREFIX/$file" ]] || { echo "not installed: $file"; exit 1; }
done
"$PREFIX/bin/ccrd" --help >/dev/null

# The consumer sees only the prefix (and Debian's own packages).
cmake -S "$SOURCE/tests/deploy/consumer" -B "$WORK/consumer" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$PREFIX" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF >"$WORK/consumer-configure.log"
cmake --build "$WORK/consumer" >"$WORK/consumer-build.log"

CASE=$SOURCE/tests/data/paper-supportive.json
"$WORK/consumer/ccr_consumer" "$CASE" >"$WORK/consumer.json"
"$PREFIX/bin/ccr" solve "$CASE" >"$WORK/ccr.json"
python3 - "$WORK/consumer.json" "$WORK/ccr.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
assert a["converged"] and b["converged"], "a solve did not converge"
worst = 0.0
for ra, rb in zip(a["robots"], b["robots"], strict=True):
    assert ra["name"] == rb["name"]
    worst = max(worst, max(abs(x - y) for x, y in zip(ra["tip"]["position_mm"], rb["tip"]["position_mm"])))
assert worst <= 1e-9, f"consumer's tips differ from ccr solve's by {worst} mm"
print(f"consumer == ccr solve: {len(a['robots'])} tips within {worst:.3g} mm")
PY

# pkg-config: the same library from its flags alone.
export PKG_CONFIG_PATH=$(dirname "$(find "$PREFIX" -name ccr.pc -print -quit)")
[[ -n "$PKG_CONFIG_PATH" ]] || { echo "ccr.pc not installed"; exit 1; }
[[ "$(pkg-config --variable=includedir ccr)" -ef "$PREFIX/include" ]] ||
  { echo "ccr.pc: includedir $(pkg-config --variable=includedir ccr) is not $PREFIX/include"; exit 1; }
# shellcheck disable=SC2046
c++ -std=c++17 -O1 -o "$WORK/pc_consumer" "$SOURCE/tests/deploy/consumer/main.cpp" \
  $(pkg-config --cflags --libs ccr)
"$WORK/pc_consumer" "$CASE" >"$WORK/pc.json"
cmp -s <(python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print([r["tip"] for r in d["robots"]])' "$WORK/pc.json") \
       <(python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print([r["tip"] for r in d["robots"]])' "$WORK/consumer.json") ||
  { echo "the pkg-config build's tips differ from the CMake consumer's"; exit 1; }
echo "install test: PASS (prefix $PREFIX)"
