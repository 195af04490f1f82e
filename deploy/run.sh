#!/usr/bin/env bash
# The README's run command: on a fresh Debian 12 machine, install the
# dependencies, build Release into build/ and run the main job: the ccrd model
# service, serving its built-in default system (the paper's supportive
# catheter pair, system id "default") on 127.0.0.1:50051, with Prometheus
# metrics on 127.0.0.1:9464 and its warm-start cache kept in
# build/ccrd-warm-cache.bin across runs. It runs until SIGTERM or Ctrl-C
# (then drains, saves the cache and exits 0).
#
#   deploy/run.sh [CCRD_FLAGS...]    # e.g. deploy/run.sh --listen 127.0.0.1:6000 --workers 2
#
# Extra arguments go to ccrd (ccrd --help lists them). Installation and build
# output goes to stderr; ccrd logs to stderr too. Try it from another shell:
#   build/ccr --server 127.0.0.1:50051 solve tests/data/paper-supportive.json
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
JOBS=${CCR_JOBS:-2}

{
  "$ROOT/deploy/install-deps.sh"
  generator=()
  # Keep the generator of an existing build directory (cmake refuses to switch).
  [[ -f "$ROOT/build/CMakeCache.txt" ]] || generator=(-G Ninja)
  cmake -S "$ROOT" -B "$ROOT/build" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release -DCCR_SANITIZE=OFF
  # Every program the README's tour runs: the server, the command line, the
  # load generator, the simulated driver and tracker, the Python stubs.
  cmake --build "$ROOT/build" -j "$JOBS" --target ccrd ccr ccr-load ccr-sim-driver ccr-sim-tracker ccr_python_stubs
} >&2

exec "$ROOT/build/server/ccrd" --cache-file "$ROOT/build/ccrd-warm-cache.bin" "$@"
