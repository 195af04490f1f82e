#!/usr/bin/env bash
# Install every Debian 12 package ccr needs, now and for the parts still to come
# (gRPC server, DDS bridge, metrics, Python client). Safe to run again and again:
# when everything is already installed it checks with dpkg-query and returns in
# well under a second, without touching the network.
#
#   deploy/install-deps.sh            # as root, or as a user with sudo
#
# Non-interactive (DEBIAN_FRONTEND=noninteractive, -y); `apt-get update` runs at
# most once, and only when something is missing.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config clang-format
  # the model
  libeigen3-dev
  # API: protobuf schema, gRPC service and client stubs, standard health proto
  libprotobuf-dev protobuf-compiler libgrpc++-dev protobuf-compiler-grpc grpc-proto libssl-dev
  # DDS bridge (C API + idlc); trackers over OpenIGTLink (PlusServer)
  cyclonedds-dev cyclonedds-tools libopenigtlink-dev
  # Boost.Asio (header-only) for the server's worker pool
  libboost-dev libboost-system-dev
  # tests and benchmarks (openssl: the throwaway certificates of ccrd's TLS test)
  libgtest-dev libgmock-dev libbenchmark-dev openssl
  # deployment checks (systemd-analyze verify/security of deploy/ccrd.service)
  systemd
  # the replicas-across-hosts test (ip netns, veth, bridge)
  iproute2
  # the container and Kubernetes manifests test (YAML)
  python3-yaml
  # fuzzing (tests/fuzz: clang's libFuzzer and sanitizer runtimes)
  clang libclang-rt-14-dev
  # metrics
  prometheus-cpp-dev
  # Python client (for /usr/bin/python3); the client/python package: numpy
  # arrays, installed with Debian's pip into a venv (setuptools, wheel)
  python3-grpcio python3-grpc-tools python3-numpy python3-venv python3-pip python3-setuptools python3-wheel
  # the ROS 2 wire test's independent CDR encoder (npm packages pinned by
  # tests/dds/ros2/package-lock.json, installed below); Debian's npm is added
  # below unless an npm is there already (a nodejs build that bundles one
  # conflicts with Debian's npm package)
  nodejs
  # the web view's browser test (tests/web: headless, driven by playwright-core
  # with this executable; no browser is downloaded)
  chromium
)

# The npm packages, exactly as each package-lock.json pins them:
#   tests/dds/ros2  Foxglove's ROS 2 CDR encoder (the ROS 2 wire test)
#   client/web      three.js, compiled into ccrd for its web view (the build needs it)
#   tests/web       playwright-core, which drives Debian's chromium in the browser test
# `npm ci` when node_modules does not hold that lock yet (npm keeps a copy of
# the lock it installed in node_modules/.package-lock.json), so a second run
# touches no network.
NPM_DIRS=(tests/dds/ros2 client/web tests/web)
install_npm_packages() {
  local root dir rel
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
  for rel in "${NPM_DIRS[@]}"; do
    dir="$root/$rel"
    [[ -f "$dir/package-lock.json" ]] || continue
    if [[ -f "$dir/node_modules/.package-lock.json" ]] &&
      node -e 'const a = require(process.argv[1]).packages, b = require(process.argv[2]).packages;
               for (const k of Object.keys(a)) if (k && (!b[k] || b[k].version !== a[k].version)) process.exit(1);' \
        "$dir/package-lock.json" "$dir/node_modules/.package-lock.json" 2>/dev/null; then
      continue
    fi
    echo "install-deps: npm ci in $rel"
    # PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD: playwright-core downloads nothing by
    # itself; said anyway, so that no install step ever fetches a browser.
    (cd "$dir" && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error)
  done
}

# One dpkg-query for all packages (unknown ones are simply absent from its output).
declare -A installed=()
while read -r name status; do
  if [[ "$status" == installed ]]; then installed[$name]=1; fi
done < <(dpkg-query -W -f='${Package} ${db:Status-Status}\n' "${PACKAGES[@]}" 2>/dev/null || true)

missing=()
for pkg in "${PACKAGES[@]}"; do
  [[ -n "${installed[$pkg]:-}" ]] || missing+=("$pkg")
done
command -v npm >/dev/null 2>&1 || missing+=(npm)

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#PACKAGES[@]} packages already installed"
  install_npm_packages
  exit 0
fi

echo "install-deps: installing ${#missing[@]} missing package(s): ${missing[*]}"

if ((EUID == 0)); then
  as_root=()
elif command -v sudo >/dev/null 2>&1; then
  as_root=(sudo)
else
  echo "install-deps: not root and sudo is not available; run this script as root" >&2
  exit 1
fi

# Wait for another apt/dpkg (e.g. unattended-upgrades on a fresh machine)
# instead of failing on its lock. Every package the project needs is listed
# above, so recommends are not installed.
apt_opts=(-y -q -o DPkg::Lock::Timeout=600)

"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get "${apt_opts[@]}" update
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get "${apt_opts[@]}" install --no-install-recommends "${missing[@]}"

install_npm_packages
echo "install-deps: done"
