#!/usr/bin/env bash
# The install test: `cmake --install` of the build tree into a fresh prefix,
# then a separate consumer project (tests/deploy/consumer) configured against
# that prefix alone with find_package(ccr), built, and run on the paper case;
# its tips must equal `ccr solve`'s (the installed ccr program's) to 1e-9 mm.
# The consumer is compiled for another instruction set than the library
# (-march=x86-64-v2 against the library's -march=native) and must not be
# handed -march or EIGEN_DONT_VECTORIZE by the package: the installed
# headers' structs must have one layout whatever the consumer's flags. Only
# the installed libraries' headers are installed. The pkg-config file is
# checked too: it must name the installed headers and libraries, and a
# program compiled with its flags alone must link.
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
for file in include/ccr/report.hpp include/ccr/svg.hpp include/ccr/rod.hpp; do
  [[ ! -e "$PREFIX/$file" ]] || { echo "installed, but no installed library's header: $file"; exit 1; }
done
"$PREFIX/bin/ccrd" --help >/dev/null
# No instruction set or Eigen configuration is forced on a consumer.
if grep -rEn --include='*.cmake' --include='*.pc' -- '-march|EIGEN_DONT_VECTORIZE' "$PREFIX"; then
  echo "the installed package forces a compile flag on its consumers"
  exit 1
fi
CONSUMER_ARCH=-march=x86-64-v2

# The consumer sees only the prefix (and Debian's own packages).
cmake -S "$SOURCE/tests/deploy/consumer" -B "$WORK/consumer" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$PREFIX" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF -DCMAKE_CXX_FLAGS="$CONSUMER_ARCH" \
  >"$WORK/consumer-configure.log"
cmake --build "$WORK/consumer" -v >"$WORK/consumer-build.log"
grep -q -- "$CONSUMER_ARCH" "$WORK/consumer-build.log" || { echo "the consumer was not built with $CONSUMER_ARCH"; exit 1; }
if grep -qE -- '-march=native|EIGEN_DONT_VECTORIZE' "$WORK/consumer-build.log"; then
  echo "the consumer was built with the library's flags"
  exit 1
fi

CASE=$SOURCE/tests/data/paper-supportive.json
"$WORK/consumer/ccr_consumer" "$CASE" "$WORK/consumer-tips.txt" >"$WORK/consumer.json"
"$PREFIX/bin/ccr" solve "$CASE" >"$WORK/ccr.json"
python3 - "$WORK/consumer.json" "$WORK/ccr.json" "$WORK/consumer-tips.txt" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
assert a["converged"] and b["converged"], "a solve did not converge"
# The tips as the consumer's own code read them from the Solution struct.
own = [line.split() for line in open(sys.argv[3])]
worst = worst_q = 0.0
for ra, rb, ro in zip(a["robots"], b["robots"], own, strict=True):
    assert ra["name"] == rb["name"] == ro[0]
    for tip in (ra["tip"], {"position_mm": [float(x) for x in ro[1:4]],
                            "orientation_wxyz": [float(x) for x in ro[4:8]]}):
        worst = max(worst, max(abs(x - y) for x, y in zip(tip["position_mm"], rb["tip"]["position_mm"])))
        # The orientation follows the position in PoseResult: a struct laid
        # out otherwise in the consumer reads it from other bytes.
        worst_q = max(worst_q, max(abs(x - y) for x, y in zip(tip["orientation_wxyz"],
                                                              rb["tip"]["orientation_wxyz"])))
assert worst <= 1e-9, f"consumer's tips differ from ccr solve's by {worst} mm"
assert worst_q <= 1e-12, f"consumer's tip orientations differ from ccr solve's by {worst_q}"
print(f"consumer == ccr solve: {len(a['robots'])} tips within {worst:.3g} mm, {worst_q:.3g} in orientation")
PY

# pkg-config: the same library from its flags alone.
export PKG_CONFIG_PATH=$(dirname "$(find "$PREFIX" -name ccr.pc -print -quit)")
[[ -n "$PKG_CONFIG_PATH" ]] || { echo "ccr.pc not installed"; exit 1; }
[[ "$(pkg-config --variable=includedir ccr)" -ef "$PREFIX/include" ]] ||
  { echo "ccr.pc: includedir $(pkg-config --variable=includedir ccr) is not $PREFIX/include"; exit 1; }
# shellcheck disable=SC2046
c++ -std=c++17 -O1 $CONSUMER_ARCH -o "$WORK/pc_consumer" "$SOURCE/tests/deploy/consumer/main.cpp" \
  $(pkg-config --cflags --libs ccr)
"$WORK/pc_consumer" "$CASE" >"$WORK/pc.json"
cmp -s <(python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print([r["tip"] for r in d["robots"]])' "$WORK/pc.json") \
       <(python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print([r["tip"] for r in d["robots"]])' "$WORK/consumer.json") ||
  { echo "the pkg-config build's tips differ from the CMake consumer's"; exit 1; }
echo "install test: PASS (prefix $PREFIX)"
