// ccrd as a process (tests/integration/server_harness.hpp): its answers are
// the library's, bad input is INVALID_ARGUMENT naming the field while the
// server keeps serving, registered systems, SolveStream, the remote CLI,
// metrics, the Python example, ccr-load, and 64 concurrent clients.
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include <atomic>

#include "ccr/jacobian.hpp"
#include "server_harness.hpp"

namespace ccr::test {
namespace {

const std::vector<std::string> kReferenceCases = {"paper-supportive.json", "public-comanip.json",
                                                  "public-revolute-3d.json", "public-single-loaded.json",
                                                  "public-weld-3d.json"};

/// Tips and wrenches of a warm-started solve agree with a cold one to this
/// (mm, rad, N, N*mm, relative above 1): far above the solver's tolerance
/// (1e-10 of the length scale), far below any modelling difference.
constexpr double kSameEquilibrium = 1e-6;

TEST_F(ServerTest, SolveAnswersAreTheLibrarysForEveryReferenceCase) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  for (const std::string& name : kReferenceCases) {
    v1::Case request = caseMessage(name);
    request.set_shape_points(7);
    const LibraryAnswer library = librarySolve(caseFromProto(request));

    // First sight: a cold solve, the very computation the library makes.
    v1::SolveResult first;
    ASSERT_TRUE(client.solve(request, &first).ok()) << name;
    EXPECT_FALSE(first.warm_start().warm_started()) << name;
    EXPECT_EQ(first.warm_start().system_hash().size(), 32u);
    EXPECT_EQ(comparableJson(library.result), comparableJson(first)) << name;

    // Again: seeded from the cache at distance 0, the same equilibrium.
    v1::SolveResult again;
    ASSERT_TRUE(client.solve(request, &again).ok()) << name;
    EXPECT_TRUE(again.warm_start().warm_started()) << name;
    EXPECT_EQ(again.warm_start().distance(), 0.0) << name;
    EXPECT_EQ(again.continuation_steps(), 0) << name;
    expectSameEquilibrium(library.result, again, kSameEquilibrium, name + " (cached)");

    // Half a millimetre away: a Solve is answered by the cold solve there
    // (the cache must not change an answer), the library's
    // equilibrium (to rounding: the server's System took its SND scales
    // from the first request's actuation, the library's from this one).
    const v1::Case nearby = shifted(request, -0.5);
    v1::SolveResult near_result;
    ASSERT_TRUE(client.solve(nearby, &near_result).ok()) << name;
    EXPECT_FALSE(near_result.warm_start().warm_started()) << name;
    EXPECT_EQ(near_result.warm_start().mode(), "COLD_EQUIVALENT") << name;
    expectSameEquilibrium(librarySolve(caseFromProto(nearby)).result, near_result, kSameEquilibrium,
                          name + " (-0.5 mm, cold)");
    // A stream follows its history instead: after the request itself, the
    // nearby one starts warm from it, and the cached seed carries its
    // actuation tangent: fewer LM iterations than the library's warm start
    // from the bare state of the same solve.
    auto stream = client.openStream();
    v1::SolveResult streamed, streamed_near;
    ASSERT_TRUE(stream->solve(request, &streamed)) << name;
    ASSERT_TRUE(stream->solve(nearby, &streamed_near)) << name;
    ASSERT_TRUE(stream->finish().ok()) << name;
    EXPECT_EQ(streamed_near.warm_start().mode(), "FOLLOW_HISTORY") << name;
    EXPECT_TRUE(streamed_near.warm_start().warm_started()) << name;
    EXPECT_GT(streamed_near.warm_start().distance(), 0.0) << name;
    expectSameEquilibrium(librarySolve(caseFromProto(nearby)).result, streamed_near, kSameEquilibrium,
                          name + " (-0.5 mm, streamed warm)");
    if (library.system->unknownCount() > 0) {
      SolverState bare;
      library.workspace->saveState(bare);
      const std::vector<Actuation> q_near = System::build(caseFromProto(nearby)).nominalActuation();
      const SolveSummary from_bare =
          solve(*library.system, q_near, library.spec.solver, *library.workspace, &bare);
      ASSERT_TRUE(from_bare.converged) << name;
      EXPECT_LT(streamed_near.iterations(), from_bare.iterations) << name;
    }
  }
}

TEST_F(ServerTest, JacobianAnswersAreTheLibrarys) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  for (const std::string& name : {std::string("paper-supportive.json"), std::string("public-weld-3d.json")}) {
    const v1::Case problem = caseMessage(name);
    LibraryAnswer library = librarySolve(caseFromProto(problem));
    for (int tip = 0; tip < 2; ++tip) {
      const TipJacobian expected =
          tipJacobian(*library.system, library.q, library.spec.solver, *library.workspace, tip);
      v1::JacobianRequest request;
      *request.mutable_problem() = problem;
      request.set_tip_robot(library.system->robots()[tip].name);
      v1::JacobianResult j;
      ASSERT_TRUE(client.jacobian(request, &j).ok()) << name;
      EXPECT_TRUE(j.converged());
      EXPECT_EQ(j.robot(), library.system->robots()[tip].name);
      ASSERT_EQ(j.columns_size(), static_cast<int>(expected.columns.size()));
      for (int c = 0; c < j.columns_size(); ++c) EXPECT_EQ(j.columns(c), expected.columns[c]);
      ASSERT_EQ(j.jacobian_size(), 6 * j.columns_size());
      ASSERT_EQ(j.compliance_size(), 36);
      // The first request is cold (the library's computation exactly); the
      // second linearises a warm-started equilibrium a hair away.
      const double tol = tip == 0 ? 1e-12 : 1e-5;
      for (int r = 0; r < 6; ++r) {
        for (int c = 0; c < j.columns_size(); ++c) {
          const double e = expected.actuation(r, c);
          EXPECT_NEAR(j.jacobian(r * j.columns_size() + c), e, tol * (1 + std::abs(e)))
              << name << " " << r << "," << c;
        }
        for (int c = 0; c < 6; ++c) {
          const double e = expected.compliance(r, c);
          EXPECT_NEAR(j.compliance(r * 6 + c), e, tol * (1 + std::abs(e)))
              << name << " compliance " << r << "," << c;
        }
      }
      for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(j.tip().position_mm(i), expected.tip.position_mm[i], kSameEquilibrium);
    }
  }
}

TEST_F(ServerTest, RegisteredSystemsAnswerAsTheirFullCasesDo) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  const v1::Case weld = caseMessage("public-weld-3d.json");
  v1::SystemInfo info;
  ASSERT_TRUE(client.registerSystem("weld", weld, &info).ok());
  EXPECT_EQ(info.id(), "weld");
  EXPECT_EQ(info.hash().size(), 32u);
  ASSERT_EQ(info.robots_size(), 2);
  EXPECT_EQ(info.limits_size(), 2);
  // Idempotent for the same description; another one may not take the id.
  ASSERT_TRUE(client.registerSystem("weld", weld, &info).ok());
  EXPECT_EQ(client.registerSystem("weld", caseMessage("public-comanip.json"), &info).error_code(),
            grpc::StatusCode::ALREADY_EXISTS);

  v1::ListSystemsResponse systems;
  ASSERT_TRUE(client.listSystems(&systems).ok());
  ASSERT_EQ(systems.systems_size(), 2);
  EXPECT_EQ(systems.systems(0).id(), "default");
  EXPECT_TRUE(systems.systems(0).builtin());
  EXPECT_EQ(systems.systems(0).robots(0), "operative");
  EXPECT_EQ(systems.systems(1).id(), "weld");

  // By id + actuation = the full case at that actuation.
  const v1::Case moved = shifted(weld, -2.0);
  std::vector<Actuation> q;
  for (const auto& robot : moved.robots())
    q.push_back({robot.actuation().insertion_mm(), robot.actuation().rotation_rad(),
                 robot.actuation().curvature_per_mm()});
  v1::SolveResult by_id;
  ASSERT_TRUE(client.solveRegistered("weld", q, &by_id).ok());
  expectSameEquilibrium(librarySolve(caseFromProto(moved)).result, by_id, kSameEquilibrium, "weld by id");
  // Left out, the actuation is the registered one; "default" is the paper's pair.
  v1::Case request;
  request.set_system_id("default");
  v1::SolveResult default_result;
  ASSERT_TRUE(client.solve(request, &default_result).ok());
  expectSameEquilibrium(librarySolve(caseFromProto(caseMessage("paper-supportive.json"))).result,
                        default_result, kSameEquilibrium, "default");

  request.set_system_id("nope");
  const grpc::Status missing = client.solve(request, &default_result);
  EXPECT_EQ(missing.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(missing.error_message().rfind("system_id: no system \"nope\"", 0), 0u) << missing.error_message();
}

TEST_F(ServerTest, BadInputIsInvalidArgumentNamingTheFieldAndTheServerKeepsServing) {
  Ccrd ccrd(dir_, {"--max-message-bytes", "200000"});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  const v1::Case good = caseMessage("paper-supportive.json");

  struct Bad {
    std::string what;
    v1::Case request;
    grpc::StatusCode code;
    std::string message_start;
  };
  std::vector<Bad> bad;
  auto add = [&](std::string what, grpc::StatusCode code, std::string start, auto edit) {
    v1::Case request = good;
    edit(request);
    bad.push_back({std::move(what), std::move(request), code, std::move(start)});
  };
  const auto kInvalid = grpc::StatusCode::INVALID_ARGUMENT;
  add("negative insertion", kInvalid, "robots[1].actuation.insertion_mm: -5 is below 0",
      [](v1::Case& c) { c.mutable_robots(1)->mutable_actuation()->set_insertion_mm(-5); });
  add("NaN off the wire", kInvalid, "robots[0].base.position_mm[1]: NaN is not a finite number",
      [](v1::Case& c) { c.mutable_robots(0)->mutable_base()->mutable_position_mm()->Set(1, NAN); });
  add("a 2-vector", kInvalid, "robots[0].base.position_mm: has 2 entries, expected 3",
      [](v1::Case& c) { c.mutable_robots(0)->mutable_base()->mutable_position_mm()->RemoveLast(); });
  add("unknown robot", kInvalid, "couplings[0].b.robot",
      [](v1::Case& c) { c.mutable_couplings(0)->mutable_b()->set_robot("nobody"); });
  add("bad option", kInvalid, "solver.max_iterations",
      [](v1::Case& c) { c.mutable_solver()->set_max_iterations(0); });
  add("id and description", kInvalid, "robots: must be left out with a system_id",
      [](v1::Case& c) { c.set_system_id("default"); });
  add("wrong actuation count", kInvalid, "actuation: has 1 entries; system \"default\" has 2 robots",
      [](v1::Case& c) {
        c = v1::Case();
        c.set_system_id("default");
        c.add_actuation()->set_insertion_mm(10);
      });
  add("registered actuation out of range", kInvalid, "actuation[1].insertion_mm: 2000 is above",
      [](v1::Case& c) {
        c = v1::Case();
        c.set_system_id("default");
        c.add_actuation()->set_insertion_mm(100);
        c.add_actuation()->set_insertion_mm(2000);
      });
  add("actuation without an id", kInvalid, "actuation: goes with a system_id",
      [](v1::Case& c) { c.add_actuation()->set_insertion_mm(10); });
  add("too many robots", kInvalid, "robots: 65 robots exceed the limit of 64", [](v1::Case& c) {
    while (c.robots_size() < 65) {
      *c.add_robots() = c.robots(0);
      c.mutable_robots(c.robots_size() - 1)->set_name("r" + std::to_string(c.robots_size()));
    }
  });
  add("too many shape points", kInvalid, "shape_points: 5000 exceeds this server's limit of 2000",
      [](v1::Case& c) { c.set_shape_points(5000); });
  add("oversized message", grpc::StatusCode::RESOURCE_EXHAUSTED, "",
      [](v1::Case& c) { c.mutable_robots(0)->set_name(std::string(300000, 'x')); });

  for (const Bad& b : bad) {
    v1::SolveResult result;
    const grpc::Status status = client.solve(b.request, &result);
    EXPECT_EQ(status.error_code(), b.code) << b.what << ": " << status.error_message();
    EXPECT_EQ(status.error_message().rfind(b.message_start, 0), 0u)
        << b.what << ": " << status.error_message();
    // ...and the next good request is served.
    ASSERT_TRUE(client.solve(good, &result).ok()) << "after " << b.what;
    EXPECT_TRUE(result.converged());
  }

  v1::JacobianRequest jacobian;
  *jacobian.mutable_problem() = good;
  jacobian.set_tip_robot("nobody");
  v1::JacobianResult j;
  const grpc::Status tip = client.jacobian(jacobian, &j);
  EXPECT_EQ(tip.error_code(), kInvalid);
  EXPECT_EQ(tip.error_message().rfind("tip_robot: no robot named \"nobody\"", 0), 0u) << tip.error_message();

  v1::Case bad_description = good;
  bad_description.mutable_robots(0)->mutable_segments(0)->set_length_mm(-1);
  v1::SystemInfo info;
  const grpc::Status registered = client.registerSystem("x", bad_description, &info);
  EXPECT_EQ(registered.error_code(), kInvalid);
  EXPECT_EQ(registered.error_message().rfind("system.robots[0].segments[0].length_mm", 0), 0u)
      << registered.error_message();
  EXPECT_EQ(client.registerSystem("bad id!", good, &info).error_code(), kInvalid);
  // Registered names become ROS 2 TF frames and topics: no '-', no leading digit.
  const grpc::Status dashed = client.registerSystem("lab-2", good, &info);
  EXPECT_EQ(dashed.error_code(), kInvalid);
  EXPECT_EQ(dashed.error_message().rfind("id: \"lab-2\" has '-'", 0), 0u) << dashed.error_message();
  EXPECT_EQ(client.registerSystem("2lab", good, &info).error_code(), kInvalid);
  v1::Case dashed_robot = good;
  const std::string old_name = dashed_robot.robots(0).name();
  dashed_robot.mutable_robots(0)->set_name("op-1");
  for (v1::Coupling& c : *dashed_robot.mutable_couplings())
    for (v1::PointRef* end : {c.mutable_a(), c.mutable_b()})
      if (end->robot() == old_name) end->set_robot("op-1");
  // A full-case request may use such names (nothing is published for it) ...
  v1::SolveResult adhoc;
  EXPECT_TRUE(client.solve(dashed_robot, &adhoc).ok());
  // ... a registration may not.
  const grpc::Status robot_name = client.registerSystem("lab2", dashed_robot, &info);
  EXPECT_EQ(robot_name.error_code(), kInvalid);
  EXPECT_EQ(robot_name.error_message().rfind("system.robots[0].name: \"op-1\" has '-'", 0), 0u)
      << robot_name.error_message();
  EXPECT_TRUE(client.registerSystem("lab_2", good, &info).ok());

  std::string health;
  ASSERT_TRUE(client.health("", &health).ok());
  EXPECT_EQ(health, "SERVING");
  EXPECT_TRUE(ccrd.process().running());
}

TEST_F(ServerTest, SolveStreamAnswersInOrderAndEndsWithTheFirstBadRequest) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  const v1::Case paper = caseMessage("paper-supportive.json");
  auto stream = client.openStream();
  for (int k = 0; k < 20; ++k) {
    v1::Case request;
    request.set_system_id("default");
    v1::Actuation* a = request.add_actuation();
    a->set_insertion_mm(100 + 0.25 * k);
    a->set_curvature_per_mm(0.02);
    v1::Actuation* b = request.add_actuation();
    b->set_insertion_mm(40);
    b->set_curvature_per_mm(-0.02);
    v1::SolveResult result;
    ASSERT_TRUE(stream->solve(request, &result)) << k << ": " << stream->finish().error_message();
    EXPECT_TRUE(result.converged());
    if (k > 0) {
      EXPECT_TRUE(result.warm_start().warm_started()) << k;
    }
    if (k % 9 == 0) {
      v1::Case full = paper;
      full.mutable_robots(0)->mutable_actuation()->set_insertion_mm(100 + 0.25 * k);
      expectSameEquilibrium(librarySolve(caseFromProto(full)).result, result, kSameEquilibrium,
                            "stream step " + std::to_string(k));
    }
  }
  v1::Case bad;
  bad.set_system_id("default");
  bad.add_actuation();
  v1::SolveResult result;
  EXPECT_FALSE(stream->solve(bad, &result));
  const grpc::Status status = stream->finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status.error_message().rfind("actuation: has 1 entries", 0), 0u) << status.error_message();
}

/// The document with its "solve_time_us": ..., member taken out.
std::string withoutSolveTime(std::string json) {
  const std::string key = "\"solve_time_us\":";
  for (size_t at = json.find(key); at != std::string::npos; at = json.find(key, at)) {
    const size_t comma = json.find(',', at);
    json.erase(at, comma == std::string::npos ? std::string::npos : comma + 1 - at);
  }
  return json;
}

TEST_F(ServerTest, TheRemoteCliPrintsWhatTheInProcessCliPrints) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  const std::string paper = dataFile("paper-supportive.json");
  const ProgramRun local = runProgram(dir_, {CCR_CLI, "solve", paper, "--shape-points", "4"});
  const ProgramRun remote =
      runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "solve", paper, "--shape-points", "4"});
  ASSERT_EQ(local.status, 0) << local.err;
  EXPECT_EQ(remote.status, 0) << remote.err;
  EXPECT_EQ(withoutSolveTime(remote.out), withoutSolveTime(local.out));  // a cold solve on a fresh server
  EXPECT_EQ(remote.err, "");

  const ProgramRun local_j = runProgram(dir_, {CCR_CLI, "jacobian", paper, "--tip", "supportive"});
  if (local_j.status == 2 && local_j.err.find("not built") != std::string::npos) {
    std::cout << "(in-process ccr jacobian not built: its comparison skipped)\n";
  } else {
    const ProgramRun remote_j =
        runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "jacobian", paper, "--tip", "supportive"});
    ASSERT_EQ(local_j.status, 0) << local_j.err;
    ASSERT_EQ(remote_j.status, 0) << remote_j.err;
    // Warm-started from the solve above: equal to well within the solver's tolerance.
    expectJsonNear(parseJson(local_j.out), parseJson(remote_j.out), 1e-5, "jacobian");
  }

  const fs::path bad = dir_ / "bad.json";
  std::string text = readFile(paper);
  text.replace(text.find("\"insertion_mm\": 40"), 18, "\"insertion_mm\": -5");
  writeFile(bad, text);
  const ProgramRun local_bad = runProgram(dir_, {CCR_CLI, "solve", bad.string()});
  const ProgramRun remote_bad = runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "solve", bad.string()});
  EXPECT_EQ(local_bad.status, 2);
  EXPECT_EQ(remote_bad.status, 2);
  EXPECT_EQ(remote_bad.err, local_bad.err);
  EXPECT_EQ(remote_bad.err, "robots[1].actuation.insertion_mm: -5 is below 0\n");
  EXPECT_EQ(remote_bad.out, "");
  // The case's own shape_points is checked before --shape-points replaces it.
  std::string bad_points = readFile(paper);
  bad_points.replace(bad_points.find("\"couplings\": ["), 14, "\"shape_points\": -1, \"couplings\": [");
  writeFile(bad, bad_points);
  const ProgramRun local_points = runProgram(dir_, {CCR_CLI, "solve", bad.string(), "--shape-points", "4"});
  const ProgramRun remote_points =
      runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "solve", bad.string(), "--shape-points", "4"});
  EXPECT_EQ(local_points.status, 2);
  EXPECT_EQ(remote_points.status, 2);
  EXPECT_EQ(local_points.err, "shape_points: -1 is outside [0, 10000]\n");
  EXPECT_EQ(remote_points.err, local_points.err);
  EXPECT_EQ(remote_points.out, "");

  const ProgramRun health = runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "health"});
  EXPECT_EQ(health.status, 0) << health.err;
  EXPECT_EQ(health.out, "{\"service\": \"\", \"status\": \"SERVING\"}\n");
  const ProgramRun systems = runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "systems"});
  EXPECT_EQ(systems.status, 0) << systems.err;
  EXPECT_NE(systems.out.find("\"id\":\"default\""), std::string::npos) << systems.out;

  // Nothing listens on port 1 of loopback.
  const ProgramRun unreachable =
      runProgram(dir_, {CCR_CLI, "--server", "127.0.0.1:1", "--timeout-ms", "3000", "health"});
  EXPECT_EQ(unreachable.status, 1);
  EXPECT_NE(unreachable.err.find("UNAVAILABLE"), std::string::npos) << unreachable.err;
}

/// `ccr --server ik --target-object` (over the wire): the
/// peer's Stewart-Gough platform put on a pose through ccrd prints what the
/// in-process command prints, and the request's misuse is refused naming
/// the field.
TEST_F(ServerTest, ObjectIkThroughTheServerPrintsWhatTheInProcessCliPrints) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  const std::string peer = dataFile("peer-stewart-gough.json");
  const std::vector<std::string> args = {"ik",
                                         peer,
                                         "--target-object",
                                         "platform",
                                         "--target-position-mm",
                                         "1,22,478",
                                         "--target-orientation-wxyz",
                                         "0.9999,0.01,0,0"};
  std::vector<std::string> local_argv = {CCR_CLI}, remote_argv = {CCR_CLI, "--server", ccrd.target()};
  local_argv.insert(local_argv.end(), args.begin(), args.end());
  remote_argv.insert(remote_argv.end(), args.begin(), args.end());
  const ProgramRun local = runProgram(dir_, local_argv);
  const ProgramRun remote = runProgram(dir_, remote_argv);
  ASSERT_EQ(local.status, 0) << local.err << local.out;
  EXPECT_EQ(remote.status, 0) << remote.err;
  EXPECT_EQ(withoutTimes(parseJson(remote.out)).DebugString(),
            withoutTimes(parseJson(local.out)).DebugString());
  EXPECT_NE(local.out.find("\"converged\": true"), std::string::npos) << local.out;

  Client client(ccrd.clientOptions());
  v1::IkRequest request;
  *request.mutable_problem() = caseMessage("peer-stewart-gough.json");
  for (double v : {1.0, 22.0, 478.0}) request.add_target_position_mm(v);
  auto refused = [&](v1::IkRequest r, const std::string& field) {
    v1::IkResult result;
    const grpc::Status status = client.inverseKinematics(r, &result);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT)
        << field << ": " << status.error_message();
    EXPECT_EQ(status.error_message().rfind(field, 0), 0u) << field << " -> " << status.error_message();
  };
  v1::IkRequest unknown = request;
  unknown.set_target_object("lid");
  refused(unknown, "target_object");
  v1::IkRequest with_tip = request;
  with_tip.set_target_object("platform");
  with_tip.set_tip_robot("leg0");
  refused(with_tip, "tip_robot");
  v1::IkRequest with_restarts = request;
  with_restarts.set_target_object("platform");
  with_restarts.set_max_restarts(3);
  refused(with_restarts, "max_restarts");
  v1::IkRequest nan_target = request;
  nan_target.set_target_object("platform");
  nan_target.set_target_position_mm(1, std::nan(""));
  refused(nan_target, "target_position_mm");
}

TEST_F(ServerTest, AnalysisRpcsAnswerAsTheLibraryAndTheInProcessCli) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  const std::string paper = dataFile("paper-supportive.json");
  // The same command in-process and through ccrd: the same document, up to
  // wall times (and, where the server warm-starts, the solver's tolerance).
  auto both = [&](const std::vector<std::string>& args, double tol) {
    std::vector<std::string> local = {CCR_CLI}, remote = {CCR_CLI, "--server", ccrd.target()};
    local.insert(local.end(), args.begin(), args.end());
    remote.insert(remote.end(), args.begin(), args.end());
    const ProgramRun l = runProgram(dir_, local), r = runProgram(dir_, remote);
    EXPECT_EQ(l.status, 0) << l.err;
    EXPECT_EQ(r.status, l.status) << r.err;
    if (l.status == 0 && r.status == 0)
      expectJsonNear(withoutTimes(parseJson(l.out)), withoutTimes(parseJson(r.out)), tol, args.front());
  };
  both({"ik", paper, "--target-position-mm", "-60,0,170", "--free", "operative"}, 1e-5);
  // Every sample is a cold solve: fewer under the sanitizers (20 s there with 100).
  const std::string samples = sanitizerBuild() ? "25" : "100";
  both({"workspace", paper, "--samples", samples, "--vary",
        "operative.insertion_mm,operative.curvature_per_mm", "--csv", (dir_ / "tips.csv").string()},
       0.0);  // built per request, as in-process: bit for bit
  const std::string local_csv = readFile(dir_ / "tips.csv");
  both({"workspace", paper, "--samples", samples, "--robot", "operative"}, 0.0);
  both({"dexterity", paper, "--point-mm", "-64.48,0,166.46", "--samples", "8"}, 0.0);
  // Samples without an equilibrium are listed remotely as in-process (13 of these
  // 25: paper-apart.json is the paper pair with the supportive base 200 mm
  // further out and insertions up to 200 mm, so that many insertions cannot
  // close the joint; since the cold solve's line from a nearby start, the paper
  // case's own grids answer every sample. Release only; the split workspace test
  // runs the same report path under the sanitizers).
  if (!sanitizerBuild()) {
    const std::vector<std::string> unanswered = {
        "workspace", dataFile("paper-apart.json"),
        "--samples", "25",
        "--vary",    "operative.insertion_mm,supportive.insertion_mm"};
    both(unanswered, 0.0);
    const ProgramRun listed =
        runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), unanswered[0], unanswered[1], unanswered[2],
                          unanswered[3], unanswered[4], unanswered[5]});
    EXPECT_NE(listed.out.find("\"unanswered\": [{\"sample\""), std::string::npos) << listed.out;
    std::vector<std::string> follow = unanswered;
    follow.insert(follow.end(), {"--answer", "follow-path"});
    both(follow, 0.0);
  }

  // The remote --csv wrote the same tips (the second run above overwrote the file).
  const ProgramRun csv = runProgram(
      dir_, {CCR_CLI, "--server", ccrd.target(), "workspace", paper, "--samples", samples, "--vary",
             "operative.insertion_mm,operative.curvature_per_mm", "--csv", (dir_ / "remote.csv").string()});
  EXPECT_EQ(csv.status, 0) << csv.err;
  EXPECT_EQ(readFile(dir_ / "remote.csv"), local_csv);
  EXPECT_EQ(std::count(local_csv.begin(), local_csv.end(), '\n'), std::stoi(samples));

  Client client(ccrd.clientOptions());
  // Workspace streams progress before its result.
  v1::WorkspaceRequest workspace;
  *workspace.mutable_problem() = caseMessage("paper-supportive.json");
  workspace.set_samples(std::stoi(samples));
  workspace.add_vary("operative.insertion_mm");
  workspace.add_vary("operative.curvature_per_mm");
  workspace.set_progress_every(5);
  std::vector<long long> progress;
  v1::WorkspaceResult result;
  ASSERT_TRUE(
      client.workspace(workspace, &result, [&](long long done, long long) { progress.push_back(done); })
          .ok());
  EXPECT_EQ(result.samples(), std::stoi(samples));
  EXPECT_GE(progress.size(), 2u);  // at least one report, then the result's
  EXPECT_EQ(progress.back(), std::stoi(samples));
  // Bad analysis input names its field.
  workspace.set_samples(300000);
  EXPECT_EQ(client.workspace(workspace, &result).error_message().rfind("samples: 300000 exceeds", 0), 0u);
  v1::IkRequest ik;
  *ik.mutable_problem() = caseMessage("paper-supportive.json");
  v1::IkResult ik_result;
  const grpc::Status no_target = client.inverseKinematics(ik, &ik_result);
  EXPECT_EQ(no_target.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(no_target.error_message().rfind("target_position_mm: has 0 entries", 0), 0u)
      << no_target.error_message();
  ik.add_target_position_mm(-60);
  ik.add_target_position_mm(0);
  ik.add_target_position_mm(170);
  ik.add_free("nobody.insertion_mm");
  EXPECT_EQ(client.inverseKinematics(ik, &ik_result).error_message().rfind("free", 0), 0u);
  v1::DexterityRequest dexterity;
  *dexterity.mutable_problem() = caseMessage("paper-supportive.json");
  dexterity.add_point_mm(NAN);
  v1::DexterityResult dexterity_result;
  EXPECT_EQ(client.dexterity(dexterity, &dexterity_result).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  // A deadline stops a long sampling promptly; the server carries on.
  workspace.set_samples(200000);
  workspace.clear_vary();
  const Clock::time_point start = Clock::now();
  const grpc::Status stopped = client.workspace(workspace, &result, nullptr, std::chrono::milliseconds(200));
  EXPECT_EQ(stopped.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - start).count(), 2.0 * slowdown());
  v1::SolveResult solved;
  v1::Case request;
  request.set_system_id("default");
  EXPECT_TRUE(client.solve(request, &solved).ok());
}

TEST_F(ServerTest, MetricsAreServedOverHttpOnLoopback) {
  Ccrd ccrd(dir_, {"--metrics-listen", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  ASSERT_GT(ccrd.metricsPort(), 0);
  Client client(ccrd.clientOptions());
  v1::Case request = caseMessage("paper-supportive.json");
  v1::SolveResult result;
  // Three cold solves a millimetre apart (a Solve is answered cold unless
  // the cache holds the cold answer of that very actuation), then
  // the first again: warm from its cached cold answer. A hit is a lookup the
  // cache answered: the three new actuations miss (their neighbours are no
  // seed for a cold-equivalent answer), the repeated one hits.
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(client.solve(shifted(request, -1.0 * i), &result).ok());
  ASSERT_TRUE(client.solve(request, &result).ok());
  request.mutable_robots(0)->mutable_actuation()->set_insertion_mm(-1);
  EXPECT_FALSE(client.solve(request, &result).ok());
  const std::vector<std::string> expectations = {
      "ccrd_requests_total{code=\"OK\",rpc=\"Solve\"} 4",
      "ccrd_requests_total{code=\"INVALID_ARGUMENT\",rpc=\"Solve\"} 1",
      "ccrd_request_duration_seconds_bucket{code=\"OK\",rpc=\"Solve\",le=\"0.001\"}",
      "ccrd_request_duration_seconds_count{code=\"OK\",rpc=\"Solve\"} 4",
      "ccrd_solve_iterations_count{start=\"cold\"} 3",
      "ccrd_solve_iterations_count{start=\"warm\"} 1",
      "ccrd_cache_hits_total 1",
      "ccrd_cache_misses_total 3",
      "ccrd_cache_entries 3",
      "ccrd_cache_evictions_total 0",
      "ccrd_cache_bytes",
      "ccrd_in_flight 0",
      "ccrd_rejected_total{rpc=\"Solve\"} 0"};
  // A request is counted when it is done, just after its response went out:
  // scrape until the last one shows.
  std::string metrics;
  auto missing = [&] {
    for (const std::string& e : expectations)
      if (metrics.find(e) == std::string::npos) return e;
    return std::string();
  };
  for (const Clock::time_point until = Clock::now() + std::chrono::seconds(5); Clock::now() < until;) {
    metrics = httpGet(ccrd.metricsPort(), "/metrics");
    if (missing().empty()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_NE(metrics.find("200 OK"), std::string::npos) << metrics.substr(0, 200);
  EXPECT_EQ(missing(), "") << metrics;
}

TEST_F(ServerTest, ThePythonClientExampleRunsAndReflectionListsTheServices) {
  if (!fs::exists("/usr/bin/python3") ||
      runProgram(dir_, {"/usr/bin/python3", "-c", "import grpc, google.protobuf"}).status != 0)
    GTEST_SKIP() << "/usr/bin/python3 with grpc (python3-grpcio) is not installed";
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  const ProgramRun run =
      runProgram(dir_, {"/usr/bin/python3", CCR_PYTHON_EXAMPLE, "--server", ccrd.target(), "--case",
                        dataFile("paper-supportive.json"), "--steps", "6", "--stubs", CCR_PYTHON_STUBS});
  EXPECT_EQ(run.status, 0) << run.err;
  EXPECT_NE(run.out.find("\"steps\": 6, \"converged\": 6"), std::string::npos) << run.out << run.err;

  // Server reflection lists the services (what grpcurl-like tools ask first).
  const std::string script =
      "import sys; sys.path.insert(0, sys.argv[2])\n"
      "import grpc, reflection_pb2, reflection_pb2_grpc\n"
      "stub = reflection_pb2_grpc.ServerReflectionStub(grpc.insecure_channel(sys.argv[1]))\n"
      "request = reflection_pb2.ServerReflectionRequest(list_services='')\n"
      "for response in stub.ServerReflectionInfo(iter([request]), timeout=30):\n"
      "    print(' '.join(sorted(s.name for s in response.list_services_response.service)))\n";
  const ProgramRun reflection =
      runProgram(dir_, {"/usr/bin/python3", "-c", script, ccrd.target(), CCR_PYTHON_STUBS});
  EXPECT_EQ(reflection.status, 0) << reflection.err;
  EXPECT_NE(reflection.out.find("ccr.v1.ModelService"), std::string::npos) << reflection.out;
  EXPECT_NE(reflection.out.find("grpc.health.v1.Health"), std::string::npos) << reflection.out;
}

TEST_F(ServerTest, TheLoadGeneratorReportsItsFigures) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  const std::string paper = dataFile("paper-supportive.json");
  for (const std::vector<std::string>& extra : {std::vector<std::string>{"--rpc", "solve"},
                                                {"--rpc", "jacobian", "--by-id"},
                                                {"--rpc", "health"},
                                                {"--rpc", "stream", "--by-id"},
                                                {"--rpc", "solve", "--by-id", "--rate", "200"}}) {
    std::vector<std::string> argv = {CCR_LOAD_BIN, "--server",     ccrd.target(), "--case",
                                     paper,        "--duration-s", "0.5",         "--concurrency",
                                     "4",          "--warmup-s",   "0.1"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    const ProgramRun run = runProgram(dir_, argv);
    EXPECT_EQ(run.status, 0) << run.err << run.out;
    for (const char* key : {"\"requests\": ", "\"errors\": 0,", "\"throughput_rps\": ", "\"p50\": ",
                            "\"p90\": ", "\"p99\": ", "\"max\": ", "\"cache_hit_ratio\": "})
      EXPECT_NE(run.out.find(key), std::string::npos) << key << " in " << run.out;
    if (extra[1] == "stream") {  // a stream's later cases start from its history
      EXPECT_GT(loadFigure(run.out, "cache_hit_ratio"), 0.5) << run.out;
    }
  }
  // A stream runs closed loop only.
  const ProgramRun open_stream =
      runProgram(dir_, {CCR_LOAD_BIN, "--server", ccrd.target(), "--case", paper, "--duration-s", "0.5",
                        "--concurrency", "4", "--rpc", "stream", "--rate", "100"});
  EXPECT_EQ(open_stream.status, 2) << open_stream.err;
  EXPECT_NE(open_stream.err.find("--rpc stream"), std::string::npos) << open_stream.err;
}

TEST_F(ServerTest, SixtyFourConcurrentClientsForTenSecondsWithoutAnError) {
  // The sanitizer build: the same 64 clients, 3 seconds.
  const auto duration = std::chrono::seconds(sanitizerBuild() ? 3 : 10);
  Ccrd ccrd(dir_, {"--max-in-flight", "1024"});
  ASSERT_TRUE(ccrd.ok());
  const v1::Case paper = caseMessage("paper-supportive.json");
  const v1::Case weld = caseMessage("public-weld-3d.json");
  std::atomic<long> requests{0}, failures{0}, not_converged{0};
  std::atomic<bool> go{false};
  std::mutex first_error_mutex;
  std::string first_error;
  auto fail = [&](const std::string& what, const grpc::Status& s) {
    failures.fetch_add(1);
    std::lock_guard lock(first_error_mutex);
    if (first_error.empty())
      first_error = what + ": " + std::to_string(s.error_code()) + " " + s.error_message();
  };
  std::vector<std::thread> clients;
  for (int c = 0; c < 64; ++c) {
    clients.emplace_back([&, c] {
      ClientOptions options = ccrd.clientOptions();
      options.dedicated_connection = true;
      Client client(options);
      while (!go.load()) std::this_thread::yield();
      const Clock::time_point end = Clock::now() + duration;
      for (long k = 0; Clock::now() < end; ++k) {
        const double delta = 2.0 * std::sin(0.05 * k + c);  // a trajectory per client
        switch (c % 4) {
          case 0: {
            v1::JacobianRequest request;
            *request.mutable_problem() = shifted(paper, delta);
            v1::JacobianResult result;
            const grpc::Status s = client.jacobian(request, &result);
            if (!s.ok()) fail("Jacobian", s);
            if (s.ok() && !result.converged()) not_converged.fetch_add(1);
            requests.fetch_add(1);
            break;
          }
          case 1: {
            auto stream = client.openStream();
            for (int i = 0; i < 10; ++i, ++k) {
              v1::Case request;
              request.set_system_id("default");
              for (const auto& robot : paper.robots()) *request.add_actuation() = robot.actuation();
              request.mutable_actuation(0)->set_insertion_mm(100 + 2.0 * std::sin(0.05 * k + c));
              v1::SolveResult result;
              if (!stream->solve(request, &result)) break;
              if (!result.converged()) not_converged.fetch_add(1);
              requests.fetch_add(1);
            }
            const grpc::Status s = stream->finish();
            if (!s.ok()) fail("SolveStream", s);
            break;
          }
          default: {
            v1::SolveResult result;
            const grpc::Status s = client.solve(shifted(c % 4 == 2 ? paper : weld, delta), &result);
            if (!s.ok()) fail("Solve", s);
            if (s.ok() && !result.converged()) not_converged.fetch_add(1);
            requests.fetch_add(1);
          }
        }
      }
    });
  }
  go.store(true);
  for (auto& t : clients) t.join();
  EXPECT_EQ(failures.load(), 0) << first_error;
  EXPECT_EQ(not_converged.load(), 0);
  EXPECT_GT(requests.load(), 64 * (sanitizerBuild() ? 1 : 20));
  std::cout << "64 clients: " << requests.load() << " requests in " << duration.count() << " s\n";
  Client client(ccrd.clientOptions());
  std::string health;
  ASSERT_TRUE(client.health("", &health).ok());
  EXPECT_EQ(health, "SERVING");
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

}  // namespace
}  // namespace ccr::test
