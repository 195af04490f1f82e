"""ccr: the Python client of ccrd (ccr.v1.ModelService).

    import ccr
    with ccr.Client("ipv4:127.0.0.1:50051,127.0.0.1:50052", timeout_s=10) as client:
        info = client.register("paper-supportive.json", id="arm")
        result = client.solve(system_id="arm", actuation=[[100, 0, 0.02], [120, 0, 0.0]])
        print(result.robots[0].tip_position_mm)

The generated protobuf and gRPC stubs are ccr.v1.ccr_pb2 and ccr.v1.ccr_pb2_grpc.
"""
from .client import (DEFAULT_SERVICE_CONFIG, AlreadyExists, Cancelled, CcrError, Client, DeadlineExceeded,
                     IkResult, InvalidArgument, JacobianResult, NotFound, PermissionDenied, ResourceExhausted,
                     RobotState, SolveResult, SystemInfo, Unavailable, WorkspaceResult, load_case)

__all__ = ["DEFAULT_SERVICE_CONFIG", "AlreadyExists", "Cancelled", "CcrError", "Client", "DeadlineExceeded",
           "IkResult", "InvalidArgument", "JacobianResult", "NotFound", "PermissionDenied", "ResourceExhausted",
           "RobotState", "SolveResult", "SystemInfo", "Unavailable", "WorkspaceResult", "load_case"]
__version__ = "0.1.0"
