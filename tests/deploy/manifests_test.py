#!/usr/bin/python3
"""The container and Kubernetes files (deploy/Containerfile, deploy/k8s/*.yaml)
checked against the ccrd that was built, since no container engine or cluster
runs here:

- every flag they pass is one of `ccrd --help`'s, and ccrd starts with exactly
  the Deployment's arguments (addresses moved to free loopback ports, the
  cache path into a scratch folder), answers the readiness probe's health check
  SERVING, and drains on SIGTERM within terminationGracePeriodSeconds, leaving
  its cache file;
- ports, probes, the metrics annotations, the Service's target ports and the
  Containerfile's EXPOSE agree with the --listen / --metrics-listen flags;
- the cache file lies on a mounted volume (Deployment) or VOLUME (image);
- --systems-dir is the mount of the systems ConfigMap, --registrations-dir lies
  on a writable volume, and ccrd started with them serves every system of the
  ConfigMap under its key's name;
- terminationGracePeriodSeconds covers --shutdown-grace-ms + --drain-timeout-s;
- the Service is headless and selects the pods, the HPA scales the Deployment,
  the PDB selects the pods and leaves replicas up;
- the Containerfile runs deploy/install-deps.sh, starts the installed ccrd,
  and its runtime stage installs the Debian package of every shared library
  the built ccrd links (ldd), so a new dependency cannot be forgotten there;
  both final stages (the shipped image, the container test's prebuilt one)
  are that runtime stage plus an install tree.
The image itself, built and run with the Deployment's arguments, is
tests/deploy/container_test.py's.

    manifests_test.py --ccrd BIN --ccr BIN --source DIR --work DIR
"""
import argparse
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time

import yaml

# In every debian:12 image already (Essential or required by apt).
BASE_IMAGE_PACKAGES = {"libc6", "libgcc-s1", "libstdc++6", "zlib1g"}

failures = []


def check(condition, message):
    if not condition:
        failures.append(message)
    return condition


def flags_of_help(ccrd):
    text = subprocess.run([ccrd, "--help"], capture_output=True, text=True, check=True).stdout
    return set(re.findall(r"(--[a-z][a-z0-9-]*)", text)), text


def split_flags(args):
    """['--a=1', '--b', '2'] -> {'--a': '1', '--b': '2'} (in order)."""
    out, i = {}, 0
    while i < len(args):
        arg = args[i]
        if "=" in arg:
            name, value = arg.split("=", 1)
        else:
            name, value = arg, args[i + 1] if i + 1 < len(args) else ""
            i += 1
        out[name] = value
        i += 1
    return out


def port_of(address):
    return int(address.rsplit(":", 1)[1])


def help_default(help_text, flag):
    match = re.search(re.escape(flag) + r"\s.*?\(default ([0-9.]+)", help_text, re.S)
    return float(match.group(1)) if match else None


def linked_packages(binary):
    """The Debian packages owning the shared libraries `binary` links (one
    dpkg -S for all: each call reads the whole file database)."""
    paths = []
    for line in subprocess.run(["ldd", binary], capture_output=True, text=True, check=True).stdout.splitlines():
        match = re.search(r"=> (\S+)", line)
        if match:
            path = os.path.realpath(match.group(1))
            # Debian 12 has merged /usr: dpkg may know a file under either name.
            paths.append((path, path[4:] if path.startswith("/usr/") else "/usr" + path))
    owners = subprocess.run(["dpkg", "-S"] + [p for pair in paths for p in pair], capture_output=True, text=True)
    owned = {}
    for line in owners.stdout.splitlines():
        package, _, path = line.partition(": ")
        owned[path.strip()] = package.split(":")[0]
    packages = set()
    for pair in paths:
        package = owned.get(pair[0]) or owned.get(pair[1])
        if check(package, f"ldd {binary}: no Debian package owns {pair[0]}"):
            packages.add(package)
    return packages


def containerfile_checks(path, help_flags, ccrd):
    text = open(path).read()
    check("deploy/install-deps.sh" in text, "Containerfile: does not run deploy/install-deps.sh")
    check(re.search(r"^FROM \S*debian:12", text, re.M), "Containerfile: not on Debian 12")
    entry = re.search(r"^ENTRYPOINT (\[.*\])", text, re.M)
    cmd = re.search(r"^CMD (\[.*\])", text, re.M)
    check(entry and yaml.safe_load(entry.group(1)) == ["/usr/local/bin/ccrd"],
          "Containerfile: ENTRYPOINT is not the installed /usr/local/bin/ccrd")
    check("--prefix /opt/ccr" in text and "/opt/ccr /usr/local" in text,
          "Containerfile: the install prefix and the copy into /usr/local do not match ENTRYPOINT")
    args = split_flags(yaml.safe_load(cmd.group(1))) if cmd else {}
    for flag in args:
        check(flag in help_flags, f"Containerfile CMD: {flag} is not a ccrd flag")
    exposed = {int(p) for p in re.findall(r"\d+", re.search(r"^EXPOSE (.*)$", text, re.M).group(1))}
    check(exposed == {port_of(args.get("--listen", ":0")), port_of(args.get("--metrics-listen", ":0"))},
          f"Containerfile: EXPOSE {sorted(exposed)} is not the CMD's listen ports")
    volume = re.search(r"^VOLUME (\S+)", text, re.M)
    check(volume and os.path.dirname(args.get("--cache-file", "")) == volume.group(1),
          "Containerfile: the cache file is not in the VOLUME")
    # The runtime stage (what both final stages, the shipped image and the
    # container test's prebuilt one, start from) holds the packages and USER.
    stages = {m.group(1): m.start() for m in re.finditer(r"^FROM \S+(?: AS (\S+))?$", text, re.M) if m.group(1)}
    if not check("runtime" in stages and "build" in stages and "prebuilt" in stages,
                 "Containerfile: stages build, runtime and prebuilt expected"):
        return None
    runtime = text[stages["runtime"]:].split("\nFROM ", 1)[0]
    finals = re.findall(r"^FROM (\S+)", text[stages["runtime"]:], re.M)[1:]
    check(finals == ["runtime", "runtime"], f"Containerfile: the stages after runtime start from {finals}, not runtime")
    check(re.search(r"^COPY --from=build /opt/ccr /usr/local$", text, re.M) and
          re.search(r"^COPY opt/ccr /usr/local$", text, re.M),
          "Containerfile: the final stages do not copy /opt/ccr (the build stage's, or the context's) to /usr/local")
    check(text.rstrip().endswith("COPY --from=build /opt/ccr /usr/local"),
          "Containerfile: the last stage (the default target) is not the build stage's tree on the runtime")
    installed = set(re.findall(r"\b(lib[a-z0-9+.-]+)", runtime.split("apt-get install", 1)[-1].split("&&")[0]))
    # A sanitizer build's ccrd (deploy/test.sh's second run) links the
    # sanitizer runtimes; the image is built without them.
    linked = {p for p in linked_packages(ccrd) if not re.match(r"lib(asan|ubsan|tsan|lsan)\d*$", p)}
    missing = linked - installed - BASE_IMAGE_PACKAGES
    check(not missing, f"Containerfile: the runtime stage lacks {sorted(missing)} (ldd of the built ccrd)")
    user = re.search(r"^USER (\d+)", runtime, re.M)
    check(user and int(user.group(1)) != 0, "Containerfile: runs as root")
    return int(user.group(1)) if user else None


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--ccrd", required=True)
    parser.add_argument("--ccr", required=True)
    parser.add_argument("--source", required=True)
    parser.add_argument("--work", required=True)
    o = parser.parse_args()
    shutil.rmtree(o.work, ignore_errors=True)
    os.makedirs(o.work)

    help_flags, help_text = flags_of_help(o.ccrd)
    image_user = containerfile_checks(os.path.join(o.source, "deploy", "Containerfile"), help_flags, o.ccrd)

    docs = {}
    k8s = os.path.join(o.source, "deploy", "k8s")
    for name in sorted(os.listdir(k8s)):
        if name.endswith(".yaml"):
            for doc in yaml.safe_load_all(open(os.path.join(k8s, name))):
                docs.setdefault(doc["kind"], []).append(doc)
    for kind in ("Namespace", "Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget"):
        check(len(docs.get(kind, [])) == 1, f"k8s: expected one {kind}")
    if failures:
        return report()
    namespace = docs["Namespace"][0]["metadata"]["name"]
    for kind, items in docs.items():
        if kind != "Namespace":
            check(items[0]["metadata"].get("namespace") == namespace, f"{kind}: not in namespace {namespace}")

    deployment = docs["Deployment"][0]
    pod = deployment["spec"]["template"]
    pod_labels = pod["metadata"]["labels"]
    check(deployment["spec"]["selector"]["matchLabels"].items() <= pod_labels.items(),
          "Deployment: its selector does not select its pods")
    (container,) = pod["spec"]["containers"]
    args = split_flags(container["args"])
    for flag in args:
        check(flag in help_flags, f"Deployment args: {flag} is not a ccrd flag")
    grpc_port, metrics_port = port_of(args["--listen"]), port_of(args["--metrics-listen"])
    ports = {p["name"]: p["containerPort"] for p in container["ports"]}
    check(ports.get("grpc") == grpc_port, f"Deployment: containerPort grpc {ports.get('grpc')} != --listen")
    check(ports.get("metrics") == metrics_port, "Deployment: containerPort metrics != --metrics-listen")
    check(not args["--listen"].startswith("127."), "Deployment: --listen on loopback is unreachable in a pod")
    for probe in ("readinessProbe", "livenessProbe"):
        check(container[probe].get("grpc", {}).get("port") == grpc_port, f"Deployment: {probe} is not gRPC health on {grpc_port}")
    readiness_service = container["readinessProbe"]["grpc"].get("service", "")
    check(readiness_service in help_text, f"Deployment: readiness asks for {readiness_service!r}, which ccrd does not serve")
    annotations = pod["metadata"].get("annotations", {})
    check(annotations.get("prometheus.io/scrape") == "true", "Deployment: no prometheus.io/scrape annotation")
    check(annotations.get("prometheus.io/port") == str(metrics_port), "Deployment: prometheus.io/port != metrics port")
    check(annotations.get("prometheus.io/path") == "/metrics", "Deployment: prometheus.io/path is not /metrics")
    resources = container.get("resources", {})
    check({"cpu", "memory"} <= set(resources.get("requests", {})) and {"cpu", "memory"} <= set(resources.get("limits", {})),
          "Deployment: resource requests and limits for cpu and memory")
    cpu_limit = float(str(resources["limits"]["cpu"]).rstrip("m")) / (1000 if str(resources["limits"]["cpu"]).endswith("m") else 1)
    check(int(args.get("--workers", "0")) >= 1 and int(args["--workers"]) <= cpu_limit,
          "Deployment: --workers must be set (ccrd's default is the node's cores) and within the cpu limit")
    mounts = {m["mountPath"]: m["name"] for m in container.get("volumeMounts", [])}
    cache_dir = os.path.dirname(args.get("--cache-file", ""))
    check(cache_dir in mounts and mounts[cache_dir] in {v["name"] for v in pod["spec"].get("volumes", [])},
          "Deployment: the cache file is not on a mounted volume")
    volumes = {v["name"]: v for v in pod["spec"].get("volumes", [])}
    configmaps = {c["metadata"]["name"]: c for c in docs.get("ConfigMap", [])}
    systems = {}
    if check("--systems-dir" in args, "Deployment: no --systems-dir (the lab's systems from a ConfigMap)"):
        volume = volumes.get(mounts.get(args["--systems-dir"]), {})
        name = volume.get("configMap", {}).get("name")
        check(name in configmaps, f"Deployment: --systems-dir is not the mount of a ConfigMap of deploy/k8s ({name})")
        systems = configmaps.get(name, {}).get("data", {})
        check(systems and all(k.endswith(".json") for k in systems), "systems ConfigMap: keys are NAME.json case files")
    if check("--registrations-dir" in args, "Deployment: no --registrations-dir (registrations lost on a restart)"):
        parent = args["--registrations-dir"]
        while parent not in mounts and parent not in ("/", ""):
            parent = os.path.dirname(parent)
        check(parent in mounts and "emptyDir" in volumes.get(mounts[parent], {}) or
              "persistentVolumeClaim" in volumes.get(mounts.get(parent), {}),
              "Deployment: --registrations-dir is not on a writable volume")
    grace = pod["spec"].get("terminationGracePeriodSeconds", 30)
    shutdown_grace_s = float(args.get("--shutdown-grace-ms", help_default(help_text, "--shutdown-grace-ms"))) / 1000
    drain_s = float(args.get("--drain-timeout-s", help_default(help_text, "--drain-timeout-s")))
    check(grace >= shutdown_grace_s + drain_s + 5,
          f"Deployment: terminationGracePeriodSeconds {grace} < shutdown grace {shutdown_grace_s} s + drain {drain_s} s + 5 s to save")
    if image_user is not None:
        check(pod["spec"]["securityContext"].get("runAsUser") == image_user, "Deployment: runAsUser is not the image's USER")

    service = docs["Service"][0]
    check(service["spec"].get("clusterIP") == "None", "Service: not headless (client-side round_robin needs every pod's address)")
    check(service["spec"]["selector"].items() <= pod_labels.items(), "Service: does not select the pods")
    for port in service["spec"]["ports"]:
        target = port.get("targetPort", port["port"])
        check(target in ports or target in ports.values(), f"Service: targetPort {target} is no container port")
        if port["name"] == "grpc":
            check(port["port"] == grpc_port, "Service: grpc port != --listen port")

    hpa = docs["HorizontalPodAutoscaler"][0]["spec"]
    check(hpa["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment", "name": deployment["metadata"]["name"]},
          "HPA: does not scale the Deployment")
    check(2 <= hpa["minReplicas"] <= hpa["maxReplicas"], "HPA: replica bounds")
    pdb = docs["PodDisruptionBudget"][0]["spec"]
    check(pdb["selector"]["matchLabels"].items() <= pod_labels.items(), "PDB: does not select the pods")
    check(pdb.get("maxUnavailable", 0) < hpa["minReplicas"], "PDB: may take every replica down")

    if failures:
        return report()
    run_with_deployment_args(o, container["args"], readiness_service, grace, systems)
    return report()


def run_with_deployment_args(o, deployment_args, readiness_service, grace_s, systems):
    """ccrd with the Deployment's arguments, but on free loopback ports and with
    the cache, the registrations and the ConfigMap's files in the scratch
    folder: the readiness probe's check, the systems, then SIGTERM."""
    args, cache = [], os.path.join(o.work, "cache", "warm-cache.bin")
    os.makedirs(os.path.dirname(cache))
    systems_dir = os.path.join(o.work, "systems")
    os.makedirs(systems_dir)
    for key, text in systems.items():
        with open(os.path.join(systems_dir, key), "w") as f:
            f.write(text)
    for name, value in split_flags(deployment_args).items():
        if name in ("--listen", "--metrics-listen"):
            value = "127.0.0.1:0"
        elif name == "--cache-file":
            value = cache
        elif name == "--systems-dir":
            value = systems_dir
        elif name == "--registrations-dir":
            value = os.path.join(o.work, "cache", "registrations")
        args += [name, value]
    ready = os.path.join(o.work, "ready")
    log = open(os.path.join(o.work, "ccrd.log"), "w")
    ccrd = subprocess.Popen([o.ccrd] + args + ["--ready-file", ready], stderr=log, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (os.path.exists(ready) and open(ready).read().strip()) and time.monotonic() < deadline:
            if ccrd.poll() is not None:
                break
            time.sleep(0.05)
        if not check(ccrd.poll() is None and os.path.exists(ready), "ccrd with the Deployment's args did not start: "
                     + open(os.path.join(o.work, "ccrd.log")).read()):
            return
        grpc_port = int(open(ready).read().split()[0])
        probe = subprocess.run([o.ccr, "--server", f"127.0.0.1:{grpc_port}", "health", readiness_service],
                               capture_output=True, text=True, timeout=60)
        check(probe.returncode == 0 and "SERVING" in probe.stdout,
              f"readiness check ({readiness_service}) answered {probe.returncode}: {probe.stdout} {probe.stderr}")
        listed = subprocess.run([o.ccr, "--server", f"127.0.0.1:{grpc_port}", "systems"],
                                capture_output=True, text=True, timeout=60)
        for key in systems:
            check(re.search(r'"id":\s*"' + re.escape(key[:-len(".json")]) + '"', listed.stdout),
                  f"ccrd does not serve the ConfigMap's {key}: {listed.stdout} {listed.stderr}")
        started = time.monotonic()
        ccrd.send_signal(signal.SIGTERM)
        try:
            status = ccrd.wait(timeout=grace_s)
            check(status == 0, f"ccrd exited {status} on SIGTERM")
            print(f"SIGTERM to exit: {time.monotonic() - started:.2f} s of the {grace_s} s grace period")
        except subprocess.TimeoutExpired:
            check(False, f"ccrd did not drain within terminationGracePeriodSeconds ({grace_s} s)")
        check(os.path.exists(cache), "no cache file saved on the volume path after the drain")
    finally:
        if ccrd.poll() is None:
            ccrd.kill()
            ccrd.wait()


def report():
    if failures:
        for f in failures:
            print("FAIL:", f)
        print(f"manifests test: {len(failures)} problem(s)")
        return 1
    print("manifests test: PASS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
