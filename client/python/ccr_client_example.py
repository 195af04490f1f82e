#!/usr/bin/python3
"""A planning tool's use of ccrd from Python (Debian's python3-grpcio).

Registers a case's system once, then walks the first robot's insertion along
a short trajectory on one SolveStream (each request: the system id and the
actuation), and prints one JSON line per step plus a summary:

    /usr/bin/python3 client/python/ccr_client_example.py --server 127.0.0.1:50051 \
        --case tests/data/paper-supportive.json --steps 20 --step-mm 0.5

The stubs are generated at build time into <build>/python (CMake target
ccr_python_stubs); --stubs names that folder (default: build/python next to
this repository's root, or $CCR_PYTHON_STUBS). Use /usr/bin/python3: a
python3 earlier on PATH may be another interpreter without grpc.
"""
import argparse
import json
import os
import sys

# The same default as the C++ client's (client/ccr_client.cpp, kDefaultServiceConfig):
# round_robin over every address of the target, UNAVAILABLE retried on another replica.
DEFAULT_SERVICE_CONFIG = json.dumps({
    "loadBalancingConfig": [{"round_robin": {}}],
    "methodConfig": [{
        "name": [{"service": "ccr.v1.ModelService"}, {"service": "grpc.health.v1.Health"}],
        "retryPolicy": {"maxAttempts": 5, "initialBackoff": "0.02s", "maxBackoff": "0.5s",
                        "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]},
    }],
})


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--server", default="127.0.0.1:50051",
                        help="any gRPC target: HOST:PORT, dns:///NAME:PORT, ipv4:A:P1,B:P2,...")
    parser.add_argument("--service-config", default=None,
                        help="gRPC service config JSON (default: as ccr's C++ client, round_robin "
                             "over the target's addresses, UNAVAILABLE retried up to 5 attempts)")
    parser.add_argument("--case", required=True, help="case file (the JSON form of ccr.v1.Case)")
    parser.add_argument("--steps", type=int, default=20, help="trajectory steps")
    parser.add_argument("--step-mm", type=float, default=0.5, help="insertion step of the first robot, mm")
    parser.add_argument("--timeout-s", type=float, default=10.0, help="deadline of each call")
    parser.add_argument("--tls-ca", help="use TLS, trusting this CA certificate (PEM)")
    parser.add_argument("--stubs", default=os.environ.get("CCR_PYTHON_STUBS",
                                                          os.path.join(here, "..", "..", "build", "python")))
    args = parser.parse_args()

    sys.path.insert(0, args.stubs)
    import grpc
    from google.protobuf import json_format
    from ccr.v1 import ccr_pb2, ccr_pb2_grpc
    import health_pb2
    import health_pb2_grpc

    options = [("grpc.service_config", args.service_config or DEFAULT_SERVICE_CONFIG),
               ("grpc.enable_retries", 1),
               ("grpc.service_config_disable_resolution", 1)]
    if args.tls_ca:
        with open(args.tls_ca, "rb") as f:
            channel = grpc.secure_channel(args.server, grpc.ssl_channel_credentials(root_certificates=f.read()),
                                          options=options)
    else:
        channel = grpc.insecure_channel(args.server, options=options)

    health = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(service="ccr.v1.ModelService"),
                                                       timeout=args.timeout_s)
    if health.status != health_pb2.HealthCheckResponse.SERVING:
        print(json.dumps({"error": "ccrd is not serving"}))
        return 1

    stub = ccr_pb2_grpc.ModelServiceStub(channel)
    with open(args.case) as f:
        case = json_format.Parse(f.read(), ccr_pb2.Case())
    try:
        info = stub.RegisterSystem(ccr_pb2.RegisterSystemRequest(system=case), timeout=args.timeout_s)
    except grpc.RpcError as e:
        # Bad input names the field: "robots[1].actuation.insertion_mm: -5 is below 0".
        print(json.dumps({"error": e.code().name, "message": e.details()}))
        return 2

    start = [robot.actuation for robot in case.robots]

    def requests():
        for k in range(args.steps):
            request = ccr_pb2.Case(system_id=info.id)
            for i, a in enumerate(start):
                step = ccr_pb2.Actuation()
                step.CopyFrom(a)
                if i == 0:
                    step.insertion_mm = a.insertion_mm + k * args.step_mm
                request.actuation.append(step)
            yield request

    warm = 0
    converged = 0
    for k, result in enumerate(stub.SolveStream(requests(), timeout=args.timeout_s * args.steps)):
        tip = result.robots[0].tip.position_mm
        warm += result.warm_start.warm_started
        converged += result.converged
        print(json.dumps({"step": k, "converged": result.converged, "iterations": result.iterations,
                          "warm_started": result.warm_start.warm_started,
                          "seed_distance": result.warm_start.distance,
                          "tip_position_mm": list(tip)}))
    print(json.dumps({"system_id": info.id, "steps": args.steps, "converged": converged, "warm_started": warm}))
    return 0 if converged == args.steps else 3


if __name__ == "__main__":
    sys.exit(main())
