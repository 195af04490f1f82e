#!/usr/bin/python3
"""The Python package client/python as a user installs it: copied out of the
source tree, installed offline (pip --no-index --no-build-isolation) into a
fresh `python3 -m venv --system-site-packages` that sees Debian's grpcio,
protobuf and numpy, then its tests (client/python/tests/test_client.py) run
from that venv against three real ccrd replicas on 127.0.0.1. First, the
package's generated stubs must be the build's (ccr_python_stubs): a proto
change needs them copied again.

    package_test.py --ccrd BIN --ccr BIN --source DIR --stubs BUILD/python --work DIR
"""
import argparse
import filecmp
import os
import shutil
import signal
import subprocess
import sys
import time

PYTHON = "/usr/bin/python3"  # Debian's, with python3-grpcio (not a pyenv one on PATH)


def start_ccrd(ccrd, work, name):
    ready = os.path.join(work, name + ".ready")
    log = open(os.path.join(work, name + ".log"), "w")
    process = subprocess.Popen([ccrd, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--ready-file", ready],
                               stdin=subprocess.DEVNULL, stdout=log, stderr=log)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if os.path.exists(ready) and open(ready).read().strip():
            return process, "127.0.0.1:" + open(ready).read().split()[0]
        if process.poll() is not None:
            break
        time.sleep(0.05)
    raise SystemExit(f"ccrd {name} did not start: " + open(os.path.join(work, name + ".log")).read())


def main():
    parser = argparse.ArgumentParser()
    for flag in ("--ccrd", "--ccr", "--source", "--stubs", "--work"):
        parser.add_argument(flag, required=True)
    o = parser.parse_args()
    shutil.rmtree(o.work, ignore_errors=True)
    os.makedirs(o.work)
    package = os.path.join(os.path.abspath(o.source), "client", "python")

    stale = [name for name in ("ccr_pb2.py", "ccr_pb2_grpc.py")
             if not filecmp.cmp(os.path.join(o.stubs, "ccr", "v1", name),
                                os.path.join(package, "ccr", "v1", name), shallow=False)]
    if stale:
        print(f"FAIL: client/python/ccr/v1/{', '.join(stale)} differ from the build's stubs: "
              f"cp {o.stubs}/ccr/v1/ccr_pb2*.py {package}/ccr/v1/")
        return 1

    # A copy: pip's in-tree build writes build/ and *.egg-info next to the sources.
    copy = os.path.join(o.work, "src")
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__", "build", "*.egg-info"))
    venv = os.path.join(o.work, "venv")
    subprocess.run([PYTHON, "-m", "venv", "--system-site-packages", venv], check=True)
    env = dict(os.environ, PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_CONFIG_FILE=os.devnull)
    install = subprocess.run([os.path.join(venv, "bin", "pip"), "install", "--no-build-isolation", "--no-index",
                              copy], capture_output=True, text=True, env=env)
    if install.returncode != 0:
        print("FAIL: pip install:", install.stdout, install.stderr)
        return 1

    replicas = []
    try:
        for i in range(3):
            replicas.append(start_ccrd(o.ccrd, o.work, f"replica{i}"))
        addresses = [address for _, address in replicas]
        env = dict(os.environ, CCR_TEST_TARGET="ipv4:" + ",".join(addresses), CCR_TEST_REPLICAS=",".join(addresses),
                   CCR_TEST_CASE=os.path.join(os.path.abspath(o.source), "tests", "data", "paper-supportive.json"), CCR_CLI=o.ccr,
                   TMPDIR=o.work)
        env.pop("PYTHONPATH", None)
        run = subprocess.run([os.path.join(venv, "bin", "python"), os.path.join(package, "tests", "test_client.py")],
                             cwd=o.work, env=env, timeout=600)
        return run.returncode
    finally:
        for process, _ in replicas:
            process.send_signal(signal.SIGTERM)
        for process, _ in replicas:
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()


if __name__ == "__main__":
    sys.exit(main())
