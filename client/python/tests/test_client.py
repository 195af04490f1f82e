"""Tests of the installed ccr package against real ccrd replicas.

Run by tests/python/package_test.py, which installs the package into a fresh
venv and starts the replicas; it passes them in the environment:
CCR_TEST_TARGET (ipv4:A,B,C: all replicas), CCR_TEST_REPLICAS (A,B,C),
CCR_TEST_CASE (a case file), CCR_CLI (the ccr binary, for its answers).
"""
import json
import os
import subprocess
import sys
import unittest

import grpc
import numpy as np

import ccr
from ccr.v1 import ccr_pb2

TARGET = os.environ["CCR_TEST_TARGET"]
REPLICAS = os.environ["CCR_TEST_REPLICAS"].split(",")
CASE = os.environ["CCR_TEST_CASE"]
CLI = os.environ["CCR_CLI"]


def cli_solve(case_path):
    run = subprocess.run([CLI, "solve", case_path], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def case_at(actuation):
    """The case file's JSON with every robot's actuation replaced."""
    with open(CASE) as f:
        case = json.load(f)
    for robot, (insertion, rotation, curvature) in zip(case["robots"], actuation):
        robot["actuation"] = {"insertion_mm": insertion, "rotation_rad": rotation, "curvature_per_mm": curvature}
    return case


def nominal():
    with open(CASE) as f:
        case = json.load(f)
    return np.array([[r["actuation"].get("insertion_mm", 0.0), r["actuation"].get("rotation_rad", 0.0),
                      r["actuation"].get("curvature_per_mm", 0.0)] for r in case["robots"]])


class InstalledPackage(unittest.TestCase):
    def test_is_the_installed_copy(self):
        self.assertIn("site-packages", ccr.__file__)
        self.assertIn("site-packages", ccr_pb2.__file__)


class AgainstReplicas(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.client = ccr.Client(TARGET, timeout_s=60)

    @classmethod
    def tearDownClass(cls):
        cls.client.close()

    def test_solve_is_the_cli_answer(self):
        result = self.client.solve(CASE)
        expected = cli_solve(CASE)
        self.assertTrue(result.converged)
        self.assertEqual(result.termination, expected["termination"])
        for robot, want in zip(result.robots, expected["robots"]):
            self.assertEqual(robot.tip_position_mm.shape, (3,))
            np.testing.assert_allclose(robot.tip_position_mm, want["tip"]["position_mm"], rtol=1e-9, atol=1e-9)
        self.assertEqual(result.coupling_force_n.shape[1], 3)
        shaped = self.client.solve(CASE, shape_points=7)
        self.assertEqual(shaped.robots[0].shape_mm.shape, (7, 3))

    def test_by_id_through_every_replica_after_one_registration(self):
        info = self.client.register(CASE, id="py_arm")
        self.assertEqual(info.id, "py_arm")
        self.assertEqual(info.actuation.shape, (len(info.robots), 3))
        q0 = nominal()
        for i in range(9):
            q = q0.copy()
            q[:, 0] += 0.5 * i
            by_id = self.client.solve(system_id="py_arm", actuation=q)
            self.assertTrue(by_id.converged)
            # The same cold answer as `ccr solve` of the full case there.
            path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"ccr-py-case-{os.getpid()}-{i}.json")
            with open(path, "w") as f:
                json.dump(case_at(q), f)
            try:
                expected = cli_solve(path)
            finally:
                os.remove(path)
            for robot, want in zip(by_id.robots, expected["robots"]):
                np.testing.assert_allclose(robot.tip_position_mm, want["tip"]["position_mm"], rtol=1e-6, atol=1e-6)
        # round_robin reaches every replica once its connection is up: by-id
        # solves until each holds the system (each solve must succeed).
        def held_everywhere():
            for replica in REPLICAS:
                with ccr.Client(replica, timeout_s=60) as one:
                    if "py_arm" not in [s.id for s in one.systems()]:
                        return False
            return True
        for _ in range(100):
            if held_everywhere():
                break
            for _ in range(10):
                self.assertTrue(self.client.solve(system_id="py_arm", actuation=q0).converged)
        # Every replica answers a client that knows nothing.
        for replica in REPLICAS:
            with ccr.Client(replica, timeout_s=60) as one:
                self.assertIn("py_arm", [s.id for s in one.systems()])
                self.assertTrue(one.solve(system_id="py_arm").converged)

    def test_a_remembered_system_is_registered_where_it_is_missing(self):
        info = self.client.register(CASE)  # its hash: the same id on every replica
        for replica in REPLICAS:
            with ccr.Client(replica, timeout_s=60) as one:
                one.remember(info.id, CASE)
                self.assertTrue(one.jacobian(system_id=info.id).converged)

    def test_solve_stream_follows_a_trajectory(self):
        info = self.client.register(CASE, id="py_stream")
        q0 = nominal()
        path = []
        for i in range(6):
            q = q0.copy()
            q[0, 0] += 0.2 * i
            path.append(q)
        results = list(self.client.solve_stream(path, system_id=info.id))
        self.assertEqual(len(results), 6)
        self.assertTrue(all(r.converged for r in results))
        self.assertTrue(any(r.warm_started for r in results[1:]))
        from_case = list(self.client.solve_stream(path[:2], case=CASE))
        self.assertEqual(len(from_case), 2)

    def test_jacobian_ik_and_workspace(self):
        jac = self.client.jacobian(CASE)
        self.assertEqual(jac.jacobian.shape, (6, len(jac.columns)))
        self.assertEqual(jac.compliance.shape, (6, 6))
        q = nominal()
        q[0, 0] += 2.0
        target = self.client.solve(CASE, actuation=q).robots[0].tip_position_mm
        ik = self.client.ik(target, CASE)
        self.assertTrue(ik.converged, ik.termination)
        self.assertEqual(ik.actuation.shape, (len(ik.robots), 3))
        self.assertLess(ik.position_error_mm, 1e-3)
        seen = []
        ws = self.client.workspace(CASE, samples=8, progress=lambda done, total: seen.append((done, total)),
                                   progress_every=2, include_tips=True)
        self.assertEqual(ws.samples, 8)
        self.assertTrue(seen)
        self.assertEqual(seen[-1][1], 8)
        self.assertEqual(ws.tips_mm.shape, (ws.converged, 3))

    def test_errors_carry_the_status_and_the_field(self):
        bad = case_at(nominal() * np.array([[-1.0, 1.0, 1.0]] * len(nominal())))
        with self.assertRaises(ccr.InvalidArgument) as caught:
            self.client.solve(bad)
        self.assertEqual(caught.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(caught.exception.field, "robots[0].actuation.insertion_mm")
        self.assertIsInstance(caught.exception, ValueError)
        with self.assertRaises(ccr.NotFound) as missing:
            self.client.solve(system_id="py_nobody")
        self.assertEqual(missing.exception.field, "system_id")
        # A taken name on a replica (docs/replicas.md: names are per replica).
        other = case_at(nominal())
        other["robots"][0]["segments"][0]["length_mm"] += 1.0
        with ccr.Client(REPLICAS[0], timeout_s=60) as one:
            one.register(CASE, id="py_taken")
            with self.assertRaises(ccr.AlreadyExists) as taken:
                one.register(other, id="py_taken")
            self.assertEqual(taken.exception.field, "id")
        with self.assertRaises(ValueError):
            self.client.solve(system_id="py_taken", actuation=[1.0, 2.0])  # not one row per robot
        # A deadline the call cannot meet: a cached Solve can come back within
        # gRPC's millisecond rounding of a tiny timeout, a large cold
        # workspace cannot come back within 50 ms.
        with self.assertRaises(ccr.DeadlineExceeded):
            self.client.workspace(CASE, samples=100000, timeout_s=0.05)
        with ccr.Client("127.0.0.1:1", timeout_s=30) as nowhere:
            with self.assertRaises(ccr.Unavailable):
                nowhere.solve(CASE)


if __name__ == "__main__":
    unittest.main(verbosity=2)
