#!/usr/bin/env bash
# Install every Debian 12 package ccr needs, now and for the parts still to come
# (gRPC server, DDS bridge, metrics, Python client). Safe to run again and again:
# when everything is already installed it checks with dpkg-query and returns in
# well under a second, without touching the network.
#
#   deploy/install-deps.sh              # as root, or as a user with sudo
#   deploy/install-deps.sh --build-only # what building the installed programs needs,
#                                       # no test tools (deploy/Containerfile's build stage)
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
  # deployment checks (systemd-analyze verify/security of the installed ccrd.service)
  systemd
  # the replicas-across-hosts test (ip netns, veth, bridge)
  iproute2
  # the container and Kubernetes manifests test (YAML); the container test
  # (podman with Debian's runc, debootstrap for the base image: no registry)
  python3-yaml podman runc debootstrap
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
# What `cmake -DCCR_BUILD_TESTS=OFF` and building every installed program need
# (--build-only): the toolchain, the libraries' -dev packages, and Node for
# client/web's three.js; none of the test tools (a browser, clang, systemd...).
BUILD_PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev
  libprotobuf-dev protobuf-compiler libgrpc++-dev protobuf-compiler-grpc grpc-proto libssl-dev
  cyclonedds-dev cyclonedds-tools libopenigtlink-dev
  libboost-dev libboost-system-dev
  prometheus-cpp-dev
  nodejs
)

# The npm packages, exactly as each package-lock.json pins them:
#   tests/dds/ros2  Foxglove's ROS 2 CDR encoder (the ROS 2 wire test)
#   client/web      three.js, compiled into ccrd for its web view (the build needs it)
#   tests/web       playwright-core, which drives Debian's chromium in the browser test
# `npm ci` when node_modules does not hold that lock yet (npm keeps a copy of
# the lock it installed in node_modules/.package-lock.json), so a second run
# touches no network.
NPM_DIRS=(tests/dds/ros2 client/web tests/web)
if [[ "${1:-}" == --build-only ]]; then
  PACKAGES=("${BUILD_PACKAGES[@]}")
  NPM_DIRS=(client/web)
elif (($# > 0)); then
  echo "usage: deploy/install-deps.sh [--build-only]" >&2
  exit 2
fi

# Debian 12's own nodejs (the oldest Node the project supports). Machines that
# come with a newer Node preinstalled would hide a package that refuses this
# one, so every locked package's `engines.node` is checked against this version,
# not against the running node.
DEBIAN_NODE_VERSION=18.20.4
check_node_engines() {  # check_node_engines LOCK_FILE: exit 1 naming each package that refuses it
  node - "$1" "$DEBIAN_NODE_VERSION" <<'JS'
const [lockFile, version] = process.argv.slice(2);
const v = version.split('.').map(Number);
const cmp = (a, b) => { for (let i = 0; i < 3; ++i) if ((a[i] || 0) !== (b[i] || 0)) return (a[i] || 0) - (b[i] || 0); return 0; };
const parse = (s) => s.replace(/^v/, '').split('.').map((x) => (/^\d+$/.test(x) ? Number(x) : undefined));
// One comparator of a range: >=1.2, >1, <=2, <3, =1.2.3, ^1.2, ~1.2, 1.x, 18, *.
function admits(c) {
  const m = /^(>=|<=|>|<|=|\^|~)?\s*(.*)$/.exec(c);
  const op = m[1] || '', p = parse(m[2]);
  if (m[2] === '*' || m[2] === '' || p[0] === undefined) return true;
  const fixed = p.filter((x) => x !== undefined).length;
  const c0 = cmp(v, p);
  switch (op) {
    case '>=': return c0 >= 0;
    case '>': return c0 > 0;
    case '<=': return c0 <= 0;
    case '<': return c0 < 0;
    case '^': return c0 >= 0 && v[0] === p[0];
    case '~': return c0 >= 0 && v[0] === p[0] && (fixed < 2 || v[1] === p[1]);
    default: return p.slice(0, fixed).every((x, i) => v[i] === x);
  }
}
const inRange = (range) => range.split('||').some((alt) =>
  alt.trim().replace(/(>=|<=|>|<|=|\^|~)\s+/g, '$1').split(/\s+/).filter(Boolean).every(admits));
let bad = 0;
for (const [name, pkg] of Object.entries(require(lockFile).packages || {})) {
  const range = pkg.engines && pkg.engines.node;
  if (name && range && !inRange(range)) {
    console.error(`install-deps: ${lockFile}: ${name.replace(/^.*node_modules\//, '')}@${pkg.version} needs node ${range}; Debian 12's nodejs is ${version}: pin a version that allows it`);
    bad = 1;
  }
}
process.exit(bad);
JS
}

install_npm_packages() {
  local root dir rel
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
  for rel in "${NPM_DIRS[@]}"; do
    dir="$root/$rel"
    [[ -f "$dir/package-lock.json" ]] || continue
    check_node_engines "$dir/package-lock.json"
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
