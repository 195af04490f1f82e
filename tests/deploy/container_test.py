#!/usr/bin/python3
"""The container image (deploy/Containerfile) built with podman and run the way
deploy/k8s/deployment.yaml runs it:

- the image: by default the Containerfile's `prebuilt` stage, from this build's
  install tree (`cmake --install BUILD --prefix /opt/ccr` into a scratch build
  context), on the Debian 12 base deploy/container-base.sh makes (debootstrap
  once, then a cached tarball or the image already in podman's store; the
  runtime packages' layer is podman's layer cache). `--image NAME` checks an
  image built elsewhere instead (deploy/container-build.sh: the full
  multi-stage build);
- every installed program starts in the image (`--help`: its shared libraries
  are there), the entry point, user, ports and volume are the ones the
  Deployment relies on, and every flag of the Deployment is one of the image's
  own `ccrd --help`;
- ccrd started with exactly the Deployment's arguments and its pod security
  (read-only root without tmpfs, runAsUser, no capabilities, no new
  privileges, the cache directory a volume): the readiness probe's health
  check SERVING, /metrics answering, a Solve of the paper case equal to
  `ccr solve`'s, then SIGTERM: exit 0 within terminationGracePeriodSeconds,
  the cache saved on the volume.

Exit 77 (skipped) where podman cannot run a container (no podman or runc, not
root); a failure under CI=true, where it must run.

    container_test.py --source DIR --ccr BIN --work DIR (--build BUILD_DIR | --image NAME)
"""
import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request

import yaml

# manifests_test's helpers, without leaving a __pycache__ in the source tree.
sys.dont_write_bytecode = True
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from manifests_test import split_flags  # noqa: E402

# This kind of machine (docs/operations.md): Debian's runc, not crun, and
# explicit limits (no CAP_SYS_RESOURCE to raise them to the defaults).
PODMAN = ["podman", "--runtime", "runc"]
LIMITS = ["--ulimit", "nofile=1024:1024", "--ulimit", "nproc=1000:1000"]
TEST_IMAGE = "localhost/ccrd-test:latest"
CASE = "tests/data/paper-supportive.json"


def skip(reason):
    print(f"container test: {reason}", file=sys.stderr)
    if os.environ.get("CI") == "true":
        print("container test: FAIL (CI=true: the container test must run)", file=sys.stderr)
        sys.exit(1)
    sys.exit(77)


def run(cmd, **kw):
    kw.setdefault("capture_output", True)
    kw.setdefault("text", True)
    return subprocess.run(cmd, **kw)


def must(cmd, what, **kw):
    r = run(cmd, **kw)
    if r.returncode != 0:
        sys.exit(f"container test: FAIL: {what} (exit {r.returncode}): {' '.join(cmd)}\n{r.stdout}\n{r.stderr}")
    return r


def podman_can_run():
    if shutil.which("podman") is None:
        skip("podman not found (package podman)")
    if shutil.which("runc") is None:
        skip("runc not found (package runc)")
    if os.geteuid() != 0:
        skip("not root (the test's podman, debootstrap and volume ownership need root)")


def build_prebuilt(o, timings):
    """The prebuilt stage from this build's install tree; returns the image name."""
    env = dict(os.environ, CCR_PODMAN=" ".join(PODMAN))
    start = time.monotonic()
    must([os.path.join(o.source, "deploy", "container-base.sh")], "the Debian 12 base image", env=env)
    timings["base image"] = time.monotonic() - start
    context = os.path.join(o.work, "context")
    start = time.monotonic()
    must(["cmake", "--install", o.build, "--prefix", "/opt/ccr"], "cmake --install into the build context",
         env=dict(os.environ, DESTDIR=context))
    timings["install tree"] = time.monotonic() - start
    start = time.monotonic()
    # --network host: the runtime stage's apt-get reaches Debian's archive
    # (podman's layer cache keeps that layer while its lines are unchanged).
    must(PODMAN + ["build", "--pull=never", "--runtime", "runc"] + LIMITS +
         ["--network", "host", "--target", "prebuilt", "-t", TEST_IMAGE,
          "-f", os.path.join(o.source, "deploy", "Containerfile"), context], "podman build --target prebuilt")
    timings["podman build"] = time.monotonic() - start
    return TEST_IMAGE, sorted(os.listdir(os.path.join(context, "opt", "ccr", "bin")))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--source", required=True)
    parser.add_argument("--ccr", required=True)
    parser.add_argument("--work", required=True)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--build")
    group.add_argument("--image")
    o = parser.parse_args()
    o.work = os.path.abspath(o.work)
    podman_can_run()
    shutil.rmtree(o.work, ignore_errors=True)
    os.makedirs(o.work)
    timings = {}
    failures = []

    def check(condition, message):
        if not condition:
            failures.append(message)
        return condition

    if o.image:
        image = o.image
        listing = must(PODMAN + ["run", "--rm"] + LIMITS + ["--entrypoint", "/bin/ls", image, "/usr/local/bin"],
                       "list the image's programs")
        programs = listing.stdout.split()
    else:
        image, programs = build_prebuilt(o, timings)

    # Every installed program runs in the image: its libraries are there.
    start = time.monotonic()
    for program in programs:
        r = run(PODMAN + ["run", "--rm"] + LIMITS + ["--entrypoint", f"/usr/local/bin/{program}", image, "--help"])
        check(r.returncode == 0 and "error while loading shared libraries" not in r.stderr,
              f"image: /usr/local/bin/{program} --help exits {r.returncode}: {r.stderr.strip()[:300]}")
    timings["programs --help"] = time.monotonic() - start
    check({"ccrd", "ccr", "ccr-load", "ccr-sim-driver", "ccr-sim-tracker"} <= set(programs),
          f"image: programs missing from /usr/local/bin: {programs}")

    # The image's configuration against the Deployment.
    config = json.loads(must(PODMAN + ["image", "inspect", image], "podman image inspect").stdout)[0]["Config"]
    deployment = next(d for d in yaml.safe_load_all(open(os.path.join(o.source, "deploy", "k8s", "deployment.yaml")))
                      if d["kind"] == "Deployment")
    pod = deployment["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    security = pod["securityContext"]
    check(config.get("Entrypoint") == ["/usr/local/bin/ccrd"], f"image: Entrypoint {config.get('Entrypoint')}")
    check(config.get("User") == f"{security['runAsUser']}:{security['runAsGroup']}",
          f"image: User {config.get('User')} is not the Deployment's runAsUser:runAsGroup")
    ports = {p["name"]: p["containerPort"] for p in container["ports"]}
    exposed = {int(p.split("/")[0]) for p in config.get("ExposedPorts", {})}
    check(exposed == set(ports.values()), f"image: exposes {sorted(exposed)}, the Deployment's ports are {ports}")
    # The state ccrd writes must be an image volume; a read-only mount (the
    # systems ConfigMap) is the Deployment's alone.
    mounts = [m["mountPath"] for m in container["volumeMounts"] if not m.get("readOnly")]
    check(set(mounts) <= set(config.get("Volumes", {})), f"image: volumes {config.get('Volumes')} lack {mounts}")
    help_text = must(PODMAN + ["run", "--rm"] + LIMITS + [image, "--help"], "the image's ccrd --help").stdout
    help_flags = set(re.findall(r"(--[a-z][a-z0-9-]*)", help_text))
    args = split_flags(container["args"])
    for flag in args:
        check(flag in help_flags, f"Deployment args: {flag} is not one of the image's ccrd flags")
    readiness = container["readinessProbe"]["grpc"].get("service", "")
    check(readiness in help_text, f"readiness probe asks for {readiness!r}, which the image's ccrd does not name")
    cache_dir = os.path.dirname(args["--cache-file"])
    check(cache_dir in mounts, f"--cache-file {args['--cache-file']} is not on a volume mount")
    if failures:
        return report(failures, timings)

    # ccrd with the Deployment's arguments and pod security.
    volume = os.path.join(o.work, "cache")
    os.makedirs(volume)
    os.chown(volume, security["runAsUser"], security["runAsGroup"])
    # Each ConfigMap the Deployment mounts, as Kubernetes would: its keys as
    # files of a read-only folder.
    configmaps = {}
    for path in glob.glob(os.path.join(o.source, "deploy", "k8s", "*.yaml")):
        for doc in yaml.safe_load_all(open(path)):
            if doc and doc.get("kind") == "ConfigMap":
                configmaps[doc["metadata"]["name"]] = doc.get("data", {})
    volumes_by_name = {v["name"]: v for v in pod.get("volumes", [])}
    config_mounts = []
    for m in container["volumeMounts"]:
        source = volumes_by_name.get(m["name"], {}).get("configMap")
        if not source:
            continue
        folder = os.path.join(o.work, "configmap-" + m["name"])
        os.makedirs(folder)
        for key, text in configmaps.get(source["name"], {}).items():
            open(os.path.join(folder, key), "w").write(text)
        os.chmod(folder, 0o755)
        config_mounts += ["-v", f"{folder}:{m['mountPath']}:ro"]
    name = f"ccrd-test-{os.getpid()}"
    cmd = PODMAN + ["run", "-d", "--name", name] + LIMITS + config_mounts + [
        "--user", f"{security['runAsUser']}:{security['runAsGroup']}",
        "--read-only", "--read-only-tmpfs=false", "--cap-drop", "ALL", "--security-opt", "no-new-privileges",
        "-v", f"{volume}:{cache_dir}", "-p", f"127.0.0.1::{ports['grpc']}", "-p", f"127.0.0.1::{ports['metrics']}",
        image] + container["args"]
    start = time.monotonic()
    must(cmd, "podman run with the Deployment's args")
    try:
        serve(o, name, ports, readiness, pod.get("terminationGracePeriodSeconds", 30), volume, check, timings, start)
    finally:
        logs = run(PODMAN + ["logs", name])
        open(os.path.join(o.work, "ccrd.log"), "w").write(logs.stdout + logs.stderr)
        run(PODMAN + ["rm", "-f", name])
    if failures:
        print(open(os.path.join(o.work, "ccrd.log")).read()[-3000:], file=sys.stderr)
    return report(failures, timings)


def host_port(name, port):
    out = must(PODMAN + ["port", name, f"{port}/tcp"], "podman port").stdout.split()
    return out[0]


def serve(o, name, ports, readiness, grace_s, volume, check, timings, started):
    grpc = host_port(name, ports["grpc"])
    metrics = host_port(name, ports["metrics"])
    ccr = [o.ccr, "--server", grpc]
    # Until health answers (ccrd loads and binds first); bounded, not timed.
    for _ in range(1200):
        probe = run(ccr + ["health", readiness], timeout=60)
        if probe.returncode == 0 and "SERVING" in probe.stdout and "NOT_SERVING" not in probe.stdout:
            break
        state = run(PODMAN + ["inspect", "-f", "{{.State.Running}}", name]).stdout.strip()
        if not check(state == "true", f"ccrd exited before serving (health: {probe.stdout} {probe.stderr})"):
            return
        time.sleep(0.1)
    else:
        check(False, f"health {readiness} never SERVING: {probe.stdout} {probe.stderr}")
        return
    timings["start to SERVING"] = time.monotonic() - started
    with urllib.request.urlopen(f"http://{metrics}/metrics", timeout=30) as response:
        check(response.status == 200 and b"# TYPE" in response.read(), "/metrics on the metrics port")

    case = os.path.join(o.source, CASE)
    remote = run(ccr + ["solve", case], timeout=120)
    local = run([o.ccr, "solve", case], timeout=120)
    if check(remote.returncode == 0 and local.returncode == 0,
             f"solve: the container's exit {remote.returncode} ({remote.stderr.strip()}), ccr solve's {local.returncode}"):
        a, b = json.loads(remote.stdout), json.loads(local.stdout)
        check(a["converged"] and b["converged"], "solve: not converged")
        worst = 0.0
        for ra, rb in zip(a["robots"], b["robots"], strict=True):
            check(ra["name"] == rb["name"], "solve: robots differ")
            worst = max(worst, max(abs(x - y) for x, y in zip(ra["tip"]["position_mm"], rb["tip"]["position_mm"])))
        check(worst <= 1e-9, f"solve: the container's tips differ from ccr solve's by {worst} mm")
        print(f"container solve == ccr solve: {len(a['robots'])} tips within {worst:.3g} mm")

    stop = time.monotonic()
    must(PODMAN + ["kill", "--signal", "TERM", name], "podman kill --signal TERM")
    try:
        status = run(PODMAN + ["wait", name], timeout=grace_s).stdout.strip()
        check(status == "0", f"ccrd exited {status} on SIGTERM (a drain exits 0)")
        timings["SIGTERM to exit"] = time.monotonic() - stop
    except subprocess.TimeoutExpired:
        check(False, f"ccrd did not exit within terminationGracePeriodSeconds ({grace_s} s) of SIGTERM")
    check(os.path.exists(os.path.join(volume, "warm-cache.bin")), "no cache file on the volume after the drain")


def report(failures, timings):
    for what, seconds in timings.items():
        print(f"  {what}: {seconds:.1f} s")
    for f in failures:
        print("FAIL:", f)
    print("container test: " + (f"{len(failures)} problem(s)" if failures else "PASS"))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
