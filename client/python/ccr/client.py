"""ccr.Client: a typed client of ccrd (ccr.v1.ModelService, proto/ccr/v1/ccr.proto).

Results are dataclasses with numpy arrays (tip positions, shapes, Jacobians);
the raw protobuf message of each is kept in its ``message`` field. Failed calls
raise CcrError (a subclass per gRPC status) carrying the status code, ccrd's
message and the field it names.

Trajectories (a planner following a path, a driver) use solve_stream: the
server follows the stream's history warm. Unary solve answers every request
cold (the same answer whatever came before), which costs more per call.
"""
from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Union

import grpc
import numpy as np
from google.protobuf import json_format

from .v1 import ccr_pb2, ccr_pb2_grpc

# The C++ client's default (client/ccr_client.cpp, kDefaultServiceConfig):
# round_robin over every address of the target that reports SERVING on
# grpc.health.v1, and a call that fails UNAVAILABLE tried again on another
# replica, up to 5 attempts, backoff 20 ms doubling to at most 500 ms.
DEFAULT_SERVICE_CONFIG = json.dumps({
    "loadBalancingConfig": [{"round_robin": {}}],
    "healthCheckConfig": {"serviceName": "ccr.v1.ModelService"},
    "methodConfig": [{
        "name": [{"service": "ccr.v1.ModelService"}, {"service": "grpc.health.v1.Health"}],
        "retryPolicy": {"maxAttempts": 5, "initialBackoff": "0.02s", "maxBackoff": "0.5s",
                        "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]},
    }],
})


# ---------------------------------------------------------------------------
# Errors


class CcrError(Exception):
    """A failed call: ``code`` (grpc.StatusCode), ``message`` (ccrd's, e.g.
    "robots[1].actuation.insertion_mm: -5 is below 0"), ``field`` (the field
    the message names, "robots[1].actuation.insertion_mm", or None) and
    ``rpc`` (the method)."""

    def __init__(self, code: grpc.StatusCode, message: str, rpc: str):
        super().__init__(f"{rpc}: {code.name}: {message}")
        self.code = code
        self.message = message
        self.rpc = rpc
        head = message.split(":", 1)[0]
        self.field: Optional[str] = head if ":" in message and head and " " not in head else None


class InvalidArgument(CcrError, ValueError):
    """Bad input; ``field`` names it."""


class NotFound(CcrError, KeyError):
    """A system_id the server does not hold (and this client cannot register)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return CcrError.__str__(self)


class AlreadyExists(CcrError):
    """The id is registered with another description."""


class PermissionDenied(CcrError):
    pass


class ResourceExhausted(CcrError):
    """The server is at a limit (in-flight calls, registered systems)."""


class DeadlineExceeded(CcrError, TimeoutError):
    pass


class Unavailable(CcrError, ConnectionError):
    """No replica could be reached (after the retries of the service config)."""


class Cancelled(CcrError):
    pass


_ERRORS = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.ALREADY_EXISTS: AlreadyExists,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDenied,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhausted,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceeded,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
    grpc.StatusCode.CANCELLED: Cancelled,
}


def _error(e: grpc.RpcError, rpc: str) -> CcrError:
    code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
    details = (e.details() if hasattr(e, "details") else None) or str(e)
    return _ERRORS.get(code, CcrError)(code, details, rpc)


# ---------------------------------------------------------------------------
# Inputs

CaseLike = Union[ccr_pb2.Case, Mapping, str]
"""A case: a ccr_pb2.Case, its JSON form as a dict, or the path of a case file."""

ActuationLike = Union[np.ndarray, Sequence[Sequence[float]]]
"""One row per robot: (insertion_mm, rotation_rad, curvature_per_mm)."""


def load_case(case: CaseLike) -> ccr_pb2.Case:
    """The ccr_pb2.Case of a message, a JSON dict or a case file path."""
    if isinstance(case, ccr_pb2.Case):
        return case
    if isinstance(case, str):
        with open(case, encoding="utf-8") as f:
            return json_format.Parse(f.read(), ccr_pb2.Case())
    if isinstance(case, Mapping):
        return json_format.ParseDict(case, ccr_pb2.Case())
    raise TypeError("case: a ccr_pb2.Case, a dict of its JSON form or a case file path")


def _set_actuation(message: ccr_pb2.Case, actuation: ActuationLike) -> None:
    rows = np.asarray(actuation, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != 3:
        raise ValueError("actuation: one row (insertion_mm, rotation_rad, curvature_per_mm) per robot, "
                         f"got shape {rows.shape}")
    del message.actuation[:]
    for insertion, rotation, curvature in rows:
        message.actuation.add(insertion_mm=float(insertion), rotation_rad=float(rotation),
                              curvature_per_mm=float(curvature))


def _problem(case: Optional[CaseLike], system_id: Optional[str], actuation: Optional[ActuationLike],
             shape_points: Optional[int] = None) -> ccr_pb2.Case:
    if (case is None) == (system_id is None):
        raise ValueError("give either a case or a system_id")
    if case is not None:
        message = ccr_pb2.Case()
        message.CopyFrom(load_case(case))
        if actuation is not None:
            rows = np.asarray(actuation, dtype=float)
            if rows.shape != (len(message.robots), 3):
                raise ValueError(f"actuation: {len(message.robots)} rows of 3 expected, got shape {rows.shape}")
            for robot, (insertion, rotation, curvature) in zip(message.robots, rows):
                robot.actuation.insertion_mm = float(insertion)
                robot.actuation.rotation_rad = float(rotation)
                robot.actuation.curvature_per_mm = float(curvature)
    else:
        message = ccr_pb2.Case(system_id=system_id)
        if actuation is not None:
            _set_actuation(message, actuation)
    if shape_points is not None:
        message.shape_points = shape_points
    return message


# ---------------------------------------------------------------------------
# Results


def _vec(values) -> np.ndarray:
    return np.asarray(list(values), dtype=float)


@dataclass(frozen=True)
class RobotState:
    name: str
    tip_position_mm: np.ndarray       # (3,)
    tip_orientation_wxyz: np.ndarray  # (4,)
    shape_s_mm: np.ndarray            # (N,) arc length of each shape sample
    shape_mm: np.ndarray              # (N, 3) centreline points
    shape_orientation_wxyz: np.ndarray  # (N, 4)


@dataclass(frozen=True)
class SolveResult:
    converged: bool
    termination: str
    residual_position_mm: float
    residual_orientation_rad: float
    iterations: int
    solve_time_us: float
    warm_started: bool
    robots: List[RobotState]
    coupling_force_n: np.ndarray     # (K, 3), one row per coupling
    coupling_moment_nmm: np.ndarray  # (K, 3)
    message: ccr_pb2.SolveResult

    def robot(self, name: str) -> RobotState:
        for r in self.robots:
            if r.name == name:
                return r
        raise KeyError(name)

    @staticmethod
    def of(m: ccr_pb2.SolveResult) -> "SolveResult":
        robots = [RobotState(
            name=r.name, tip_position_mm=_vec(r.tip.position_mm), tip_orientation_wxyz=_vec(r.tip.orientation_wxyz),
            shape_s_mm=_vec(s.s_mm for s in r.shape),
            shape_mm=np.asarray([list(s.position_mm) for s in r.shape], dtype=float).reshape(-1, 3),
            shape_orientation_wxyz=np.asarray([list(s.orientation_wxyz) for s in r.shape], dtype=float).reshape(-1, 4))
            for r in m.robots]
        return SolveResult(
            converged=m.converged, termination=m.termination, residual_position_mm=m.residual_position_mm,
            residual_orientation_rad=m.residual_orientation_rad, iterations=m.iterations,
            solve_time_us=m.solve_time_us, warm_started=m.warm_start.warm_started, robots=robots,
            coupling_force_n=np.asarray([list(c.force_n) for c in m.couplings], dtype=float).reshape(-1, 3),
            coupling_moment_nmm=np.asarray([list(c.moment_nmm) for c in m.couplings], dtype=float).reshape(-1, 3),
            message=m)


@dataclass(frozen=True)
class JacobianResult:
    converged: bool
    robot: str
    rows: List[str]        # "px", "py", "pz", "rx", "ry", "rz"
    columns: List[str]     # "operative.insertion_mm", ...
    jacobian: np.ndarray   # (6, len(columns)): d(tip pose)/d(actuation)
    compliance: np.ndarray  # (6, 6): tip pose per tip force (N) and moment (N*mm)
    tip_position_mm: np.ndarray
    tip_orientation_wxyz: np.ndarray
    solve: SolveResult
    message: ccr_pb2.JacobianResult

    @staticmethod
    def of(m: ccr_pb2.JacobianResult) -> "JacobianResult":
        return JacobianResult(
            converged=m.converged, robot=m.robot, rows=list(m.rows), columns=list(m.columns),
            jacobian=_vec(m.jacobian).reshape(len(m.rows) or 6, -1), compliance=_vec(m.compliance).reshape(-1, 6),
            tip_position_mm=_vec(m.tip.position_mm), tip_orientation_wxyz=_vec(m.tip.orientation_wxyz),
            solve=SolveResult.of(m.solve), message=m)


@dataclass(frozen=True)
class IkResult:
    converged: bool
    termination: str
    robots: List[str]
    actuation: np.ndarray  # (R, 3): insertion_mm, rotation_rad, curvature_per_mm per robot
    position_error_mm: float
    orientation_error_rad: float
    iterations: int
    solves: int
    time_us: float
    message: ccr_pb2.IkResult

    @staticmethod
    def of(m: ccr_pb2.IkResult) -> "IkResult":
        return IkResult(
            converged=m.converged, termination=m.termination, robots=list(m.robots),
            actuation=np.asarray([[a.insertion_mm, a.rotation_rad, a.curvature_per_mm] for a in m.actuation],
                                 dtype=float).reshape(-1, 3),
            position_error_mm=m.position_error_mm, orientation_error_rad=m.orientation_error_rad,
            iterations=m.iterations, solves=m.solves, time_us=m.time_us, message=m)


@dataclass(frozen=True)
class WorkspaceResult:
    samples: int
    converged: int
    robot: str
    varied: List[str]
    min_mm: np.ndarray  # (3,) bounding box of the converged tips
    max_mm: np.ndarray
    volume_mm3: float   # of their convex hull
    tips_mm: np.ndarray  # (N, 3), with include_tips
    unanswered: int      # samples that did not converge
    answer: str          # "COLD" or "FOLLOW_PATH"
    time_s: float
    message: ccr_pb2.WorkspaceResult

    @staticmethod
    def of(m: ccr_pb2.WorkspaceResult) -> "WorkspaceResult":
        return WorkspaceResult(
            samples=m.samples, converged=m.converged, robot=m.robot, varied=list(m.varied), min_mm=_vec(m.min_mm),
            max_mm=_vec(m.max_mm), volume_mm3=m.volume_mm3, tips_mm=_vec(m.tips_mm).reshape(-1, 3),
            unanswered=len(m.unanswered), answer=m.answer, time_s=m.time_s, message=m)


@dataclass(frozen=True)
class SystemInfo:
    id: str
    hash: str
    robots: List[str]
    actuation: np.ndarray  # (R, 3): the registered actuation
    unknowns: int
    builtin: bool
    message: ccr_pb2.SystemInfo

    @staticmethod
    def of(m: ccr_pb2.SystemInfo) -> "SystemInfo":
        return SystemInfo(
            id=m.id, hash=m.hash, robots=list(m.robots),
            actuation=np.asarray([[a.insertion_mm, a.rotation_rad, a.curvature_per_mm] for a in m.actuation],
                                 dtype=float).reshape(-1, 3),
            unknowns=m.unknowns, builtin=m.builtin, message=m)


# ---------------------------------------------------------------------------
# The client

_UNSET = object()


class Client:
    """A channel to any gRPC target: HOST:PORT, dns:///NAME:PORT (every
    address of NAME), ipv4:A:P1,B:P2,... (a fixed list of replicas), unix:PATH.

    timeout_s is every call's deadline (None: none); each method takes its
    own timeout_s too. Thread-safe.

    Replicas: a system registered through this client (register) or given to
    remember() is known to it. A by-id call that comes back NOT_FOUND (a
    replica that never took the registration, or restarted without it) is
    sent once more with the description attached (Case.registration), and
    the next ATTACH_WINDOW calls of that id carry it too (the resend may land
    on another replica than the one that lacked it; round_robin takes the
    window's calls to every replica in turn). Each stream's first request of
    a known id carries it from the start.
    """

    ATTACH_WINDOW = 16

    def __init__(self, target: str = "127.0.0.1:50051", *, timeout_s: Optional[float] = None,
                 service_config: Optional[str] = None, credentials: Optional[grpc.ChannelCredentials] = None,
                 tls_ca_file: Optional[str] = None, max_message_bytes: int = 64 << 20, options: Sequence = ()):
        channel_options = [("grpc.service_config", service_config or DEFAULT_SERVICE_CONFIG),
                           ("grpc.enable_retries", 1),
                           # the config is ours: no DNS TXT record replaces it
                           ("grpc.service_config_disable_resolution", 1),
                           ("grpc.initial_reconnect_backoff_ms", 250),
                           ("grpc.max_reconnect_backoff_ms", 2000),
                           ("grpc.max_receive_message_length", max_message_bytes),
                           ("grpc.max_send_message_length", max_message_bytes)] + list(options)
        if tls_ca_file and credentials is None:
            with open(tls_ca_file, "rb") as f:
                credentials = grpc.ssl_channel_credentials(root_certificates=f.read())
        self._channel = (grpc.secure_channel(target, credentials, options=channel_options) if credentials
                         else grpc.insecure_channel(target, options=channel_options))
        self._stub = ccr_pb2_grpc.ModelServiceStub(self._channel)
        self._timeout_s = timeout_s
        self._lock = threading.Lock()
        self._registrations: Dict[str, ccr_pb2.RegisterSystemRequest] = {}
        self._attach_window: Dict[str, int] = {}

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- registrations ------------------------------------------------------

    def register(self, description: CaseLike, id: str = "", *, timeout_s=_UNSET) -> SystemInfo:
        """Registers the description's system under id ("": its hash, the
        same on every replica); later calls may give system_id=info.id."""
        request = ccr_pb2.RegisterSystemRequest(id=id, system=load_case(description))
        info = self._call("RegisterSystem", self._stub.RegisterSystem, request, timeout_s)
        self.remember(info.id, request.system)
        return SystemInfo.of(info)

    def remember(self, system_id: str, description: CaseLike) -> None:
        """Makes system_id's description known to this client without a call."""
        if not system_id:
            raise ValueError("system_id: give the id ccrd gave (SystemInfo.id)")
        registration = ccr_pb2.RegisterSystemRequest(id=system_id, system=load_case(description))
        with self._lock:
            self._registrations[system_id] = registration

    def systems(self, *, timeout_s=_UNSET) -> List[SystemInfo]:
        response = self._call("ListSystems", self._stub.ListSystems, ccr_pb2.ListSystemsRequest(), timeout_s)
        return [SystemInfo.of(s) for s in response.systems]

    def _registration(self, system_id: str) -> Optional[ccr_pb2.RegisterSystemRequest]:
        with self._lock:
            return self._registrations.get(system_id)

    def _attach_now(self, system_id: str) -> Optional[ccr_pb2.RegisterSystemRequest]:
        if not system_id or not self._attach_window:
            return None
        with self._lock:
            left = self._attach_window.get(system_id, 0)
            if left <= 0:
                return None
            if left == 1:
                del self._attach_window[system_id]
            else:
                self._attach_window[system_id] = left - 1
            return self._registrations.get(system_id)

    # -- calls --------------------------------------------------------------

    def _timeout(self, timeout_s):
        return self._timeout_s if timeout_s is _UNSET else timeout_s

    def _call(self, rpc: str, method, request, timeout_s):
        try:
            return method(request, timeout=self._timeout(timeout_s))
        except grpc.RpcError as e:
            raise _error(e, rpc) from None

    def _by_id(self, rpc: str, method, request, problem: ccr_pb2.Case, timeout_s):
        """The call, and once more with the registration after NOT_FOUND."""
        if not problem.HasField("registration"):
            registration = self._attach_now(problem.system_id)
            if registration is not None:
                problem.registration.CopyFrom(registration)
                try:
                    return self._call(rpc, method, request, timeout_s)
                finally:
                    problem.ClearField("registration")
        try:
            return self._call(rpc, method, request, timeout_s)
        except NotFound:
            registration = self._registration(problem.system_id) if problem.system_id else None
            if registration is None or problem.HasField("registration"):
                raise
            with self._lock:
                self._attach_window[problem.system_id] = self.ATTACH_WINDOW
            problem.registration.CopyFrom(registration)
            try:
                return self._call(rpc, method, request, timeout_s)
            finally:
                problem.ClearField("registration")

    def solve(self, case: Optional[CaseLike] = None, *, system_id: Optional[str] = None,
              actuation: Optional[ActuationLike] = None, shape_points: Optional[int] = None,
              timeout_s=_UNSET) -> SolveResult:
        """One cold solve: a case (with actuation, its robots' actuation
        replaced), or a registered system_id at an actuation (one row per
        robot; left out: the registered one)."""
        request = _problem(case, system_id, actuation, shape_points)
        return SolveResult.of(self._by_id("Solve", self._stub.Solve, request, request, timeout_s))

    def solve_stream(self, actuations: Iterable[ActuationLike], *, system_id: Optional[str] = None,
                     case: Optional[CaseLike] = None, shape_points: Optional[int] = None,
                     timeout_s=_UNSET) -> Iterator[SolveResult]:
        """A trajectory on one SolveStream: yields one result per actuation,
        in order, each solved warm from the stream's history (the way for a
        planner following a path or a driver). With case instead of system_id
        every request carries the whole case."""
        if (case is None) == (system_id is None):
            raise ValueError("give either a case or a system_id")
        base = load_case(case) if case is not None else None
        registration = self._registration(system_id) if system_id else None

        def requests():
            first = True
            for actuation in actuations:
                request = _problem(base, system_id, actuation, shape_points)
                if first and registration is not None:
                    # A stream stays on one replica: its first request
                    # registers the system there if that replica lacks it.
                    request.registration.CopyFrom(registration)
                first = False
                yield request

        try:
            for result in self._stub.SolveStream(requests(), timeout=self._timeout(timeout_s)):
                yield SolveResult.of(result)
        except grpc.RpcError as e:
            raise _error(e, "SolveStream") from None

    def jacobian(self, case: Optional[CaseLike] = None, *, system_id: Optional[str] = None,
                 actuation: Optional[ActuationLike] = None, tip_robot: str = "",
                 timeout_s=_UNSET) -> JacobianResult:
        """The tip's Jacobian d(pose)/d(actuation) and its compliance."""
        request = ccr_pb2.JacobianRequest(problem=_problem(case, system_id, actuation), tip_robot=tip_robot)
        return JacobianResult.of(self._by_id("Jacobian", self._stub.Jacobian, request, request.problem, timeout_s))

    def ik(self, target_position_mm: Sequence[float], case: Optional[CaseLike] = None, *,
           system_id: Optional[str] = None, actuation: Optional[ActuationLike] = None,
           target_orientation_wxyz: Optional[Sequence[float]] = None, tip_robot: str = "",
           free: Sequence[str] = (), tolerance_mm: Optional[float] = None, max_iterations: Optional[int] = None,
           max_restarts: Optional[int] = None, timeout_s=_UNSET) -> IkResult:
        """The actuation, inside its limits, that puts a tip on the target
        (starting from the case's or the given actuation)."""
        request = ccr_pb2.IkRequest(problem=_problem(case, system_id, actuation), tip_robot=tip_robot,
                                    target_position_mm=[float(v) for v in target_position_mm], free=list(free))
        if target_orientation_wxyz is not None:
            request.target_orientation_wxyz.extend(float(v) for v in target_orientation_wxyz)
        if tolerance_mm is not None:
            request.position_tolerance_mm = tolerance_mm
        if max_iterations is not None:
            request.max_iterations = max_iterations
        if max_restarts is not None:
            request.max_restarts = max_restarts
        return IkResult.of(self._by_id("InverseKinematics", self._stub.InverseKinematics, request,
                                       request.problem, timeout_s))

    def workspace(self, case: Optional[CaseLike] = None, *, system_id: Optional[str] = None,
                  actuation: Optional[ActuationLike] = None, samples: int = 1000, robot: str = "",
                  vary: Sequence[str] = (), include_tips: bool = False, answer: str = "",
                  progress: Optional[Callable[[int, int], None]] = None, progress_every: int = 0,
                  timeout_s=_UNSET) -> WorkspaceResult:
        """Samples the reachable tip positions; progress(done, total) is
        called for each progress message the server streams."""
        request = ccr_pb2.WorkspaceRequest(problem=_problem(case, system_id, actuation), samples=samples,
                                           robot=robot, vary=list(vary), include_tips=include_tips,
                                           answer=answer, progress_every=progress_every)

        def call(r, timeout):
            result = None
            for message in self._stub.Workspace(r, timeout=timeout):
                if progress is not None:
                    progress(message.done, message.total)
                if message.HasField("result"):
                    result = message.result
            if result is None:
                raise CcrError(grpc.StatusCode.INTERNAL, "the Workspace stream ended without a result", "Workspace")
            return result

        return WorkspaceResult.of(self._by_id("Workspace", call, request, request.problem, timeout_s))
