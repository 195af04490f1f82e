#!/usr/bin/env bash
# The image to ship, built as deploy/Containerfile says (every program compiled
# inside the image's build stage, on Debian 12), then checked as the container
# test checks its own image (tests/deploy/container_test.py --image): every
# program starts, the Deployment's arguments and pod security, health SERVING,
# a Solve equal to `ccr solve`, the SIGTERM drain. deploy/test.sh does not run
# this (the compile alone takes longer than the whole test budget on 2 cores);
# its container test builds the Containerfile's `prebuilt` stage from the
# tree the test run built instead. Run it before publishing an image.
#
#   deploy/container-build.sh [TAG]      # as root; TAG default localhost/ccrd:0.1
#
# Needs a built ccr on the host as the test's client (build/ccr, or
# CCR_CLIENT=PATH). Environment: CCR_JOBS (default: the machine's cores),
# CCR_CA_DIR (default /usr/local/share/ca-certificates: extra CA certificates
# mounted into the build, for machines that reach npm's registry through a
# proxy of their own; nothing is mounted when it holds none).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
TAG=${1:-localhost/ccrd:0.1}
CLIENT=${CCR_CLIENT:-$ROOT/build/ccr}
CA_DIR=${CCR_CA_DIR:-/usr/local/share/ca-certificates}
PODMAN=(podman --runtime runc)
LIMITS=(--ulimit nofile=1024:1024 --ulimit nproc=1000:1000)

[[ -x "$CLIENT" ]] || { echo "container-build: no ccr client at $CLIENT (build it, or set CCR_CLIENT)" >&2; exit 1; }
CCR_PODMAN="${PODMAN[*]}" "$ROOT/deploy/container-base.sh" >/dev/null
mounts=()
if compgen -G "$CA_DIR/*.crt" >/dev/null; then
  mounts=(-v "$CA_DIR:/usr/local/share/ca-certificates:ro")
fi
start=$SECONDS
"${PODMAN[@]}" build --pull=never --runtime runc "${LIMITS[@]}" --network host "${mounts[@]}" \
  ${CCR_JOBS:+--build-arg "CCR_JOBS=$CCR_JOBS"} -t "$TAG" -f "$ROOT/deploy/Containerfile" "$ROOT"
echo "container-build: image $TAG built in $((SECONDS - start)) s"
/usr/bin/python3 "$ROOT/tests/deploy/container_test.py" --image "$TAG" --source "$ROOT" --ccr "$CLIENT" \
  --work "$ROOT/build/container-build-test"
