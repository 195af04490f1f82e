// Registrations across replicas and restarts: a by-id request carries its
// system's description again after NOT_FOUND (Case.registration, sent by
// ccr::Client, the CLI and ccr-load for their caller), ccrd keeps client
// registrations in --registrations-dir and registers a lab's own systems
// from --systems-dir. Real ccrd processes on 127.0.0.1.
#include <signal.h>

#include <atomic>
#include <regex>
#include <thread>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

/// "ipv4:127.0.0.1:p1,127.0.0.1:p2,...".
std::string listTarget(const std::vector<std::unique_ptr<Ccrd>>& replicas) {
  std::string target = "ipv4:";
  for (size_t i = 0; i < replicas.size(); ++i) target += (i ? "," : "") + replicas[i]->target();
  return target;
}

/// The actuation of every robot of the paper pair with the insertions moved
/// by delta_mm, and the full case at that actuation.
std::vector<Actuation> movedActuation(const CaseSpec& spec, double delta_mm) {
  std::vector<Actuation> q;
  for (const auto& robot : spec.robots) {
    Actuation a = robot.actuation;
    a.insertion_mm += delta_mm;
    q.push_back(a);
  }
  return q;
}

CaseSpec movedCase(CaseSpec spec, double delta_mm) {
  for (auto& robot : spec.robots) robot.actuation.insertion_mm += delta_mm;
  return spec;
}

bool holds(Client& client, const std::string& id) {
  v1::ListSystemsResponse systems;
  if (!client.listSystems(&systems).ok()) return false;
  for (const auto& s : systems.systems())
    if (s.id() == id) return true;
  return false;
}

class RegistrationTest : public ServerTest {
 protected:
  std::unique_ptr<Ccrd> start(const std::string& name, std::vector<std::string> extra = {}) {
    auto ccrd = std::make_unique<Ccrd>(dir_, extra, name);
    EXPECT_TRUE(ccrd->ok()) << ccrd->log();
    return ccrd;
  }
  ClientOptions optionsFor(const std::string& target) const {
    ClientOptions o;
    o.target = target;
    o.timeout = std::chrono::milliseconds(static_cast<int>(60000 * slowdown()));
    return o;
  }
};

TEST_F(RegistrationTest, EveryReplicaAnswersByIdRequestsOfASystemRegisteredOnce) {
  std::vector<std::unique_ptr<Ccrd>> replicas;
  for (int i = 0; i < 3; ++i) replicas.push_back(start("replica" + std::to_string(i)));
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  Client client(optionsFor(listTarget(replicas)));
  v1::SystemInfo info;
  ASSERT_TRUE(client.registerSystem("arm", caseToProto(paper), &info).ok());
  // Registered on exactly one replica: the others learn it from the requests.
  int holding = 0;
  for (const auto& replica : replicas) {
    Client one(replica->clientOptions());
    holding += holds(one, "arm") ? 1 : 0;
  }
  EXPECT_EQ(holding, 1);
  // Every answer is the in-process cold solve at the same actuation.
  for (int i = 0; i < 12; ++i) {
    v1::SolveResult result;
    const grpc::Status status = client.solveRegistered("arm", movedActuation(paper, 0.5 * i), &result);
    ASSERT_TRUE(status.ok()) << i << ": " << status.error_message();
    expectSameEquilibrium(librarySolve(movedCase(paper, 0.5 * i)).result, result, 1e-6,
                          "solve " + std::to_string(i));
  }
  for (const auto& replica : replicas) {
    Client one(replica->clientOptions());  // knows nothing: the replica holds it now
    EXPECT_TRUE(holds(one, "arm")) << replica->log();
    v1::Case request;
    request.set_system_id("arm");
    v1::SolveResult result;
    EXPECT_TRUE(one.solve(request, &result).ok());
  }
}

TEST_F(RegistrationTest, EveryByIdCallRegistersOnAReplicaThatLacksTheSystem) {
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  const v1::Case description = caseToProto(paper);
  v1::Case by_id;
  by_id.set_system_id("arm");
  // Each kind of call on a replica of its own that never saw "arm".
  auto fresh = [&](const std::string& name) {
    auto ccrd = start(name);
    auto client = std::make_unique<Client>(ccrd->clientOptions());
    client->rememberSystem("arm", description);
    return std::make_pair(std::move(ccrd), std::move(client));
  };
  {
    auto [ccrd, client] = fresh("jacobian");
    v1::JacobianRequest request;
    *request.mutable_problem() = by_id;
    v1::JacobianResult result;
    const grpc::Status status = client->jacobian(request, &result);
    EXPECT_TRUE(status.ok()) << status.error_message();
  }
  {
    auto [ccrd, client] = fresh("ik");
    const LibraryAnswer target = librarySolve(movedCase(paper, 2.0));
    v1::IkRequest request;
    *request.mutable_problem() = by_id;
    for (double v : target.result.robots(0).tip().position_mm()) request.add_target_position_mm(v);
    v1::IkResult result;
    const grpc::Status status = client->inverseKinematics(request, &result);
    EXPECT_TRUE(status.ok()) << status.error_message();
    EXPECT_TRUE(result.converged());
  }
  {
    auto [ccrd, client] = fresh("workspace");
    v1::WorkspaceRequest request;
    *request.mutable_problem() = by_id;
    request.set_samples(4);
    v1::WorkspaceResult result;
    long long progress = 0;
    const grpc::Status status =
        client->workspace(request, &result, [&](long long, long long) { ++progress; });
    EXPECT_TRUE(status.ok()) << status.error_message();
    EXPECT_GT(progress, 0);
  }
  {
    auto [ccrd, client] = fresh("stream");
    auto stream = client->openStream();
    v1::SolveResult result;
    for (int i = 0; i < 3; ++i) {
      v1::Case request = by_id;
      for (const Actuation& a : movedActuation(paper, 0.3 * i)) {
        auto* out = request.add_actuation();
        out->set_insertion_mm(a.insertion_mm);
        out->set_rotation_rad(a.rotation_rad);
        out->set_curvature_per_mm(a.curvature_per_mm);
      }
      ASSERT_TRUE(stream->solve(request, &result)) << stream->finish().error_message();
      EXPECT_TRUE(result.converged());
    }
    EXPECT_TRUE(stream->finish().ok());
  }
  {  // A client that does not know the system gets NOT_FOUND, as before.
    auto ccrd = start("unknown");
    Client client(ccrd->clientOptions());
    v1::SolveResult result;
    EXPECT_EQ(client.solve(by_id, &result).error_code(), grpc::StatusCode::NOT_FOUND);
  }
}

TEST_F(RegistrationTest, ANamedIdKeepsItsDescriptionAndBadRegistrationsNameTheirField) {
  auto ccrd = start("named");
  const v1::Case paper = caseMessage("paper-supportive.json");
  const v1::Case apart = caseMessage("paper-apart.json");
  Client owner(ccrd->clientOptions());
  v1::SystemInfo info;
  ASSERT_TRUE(owner.registerSystem("arm", paper, &info).ok());
  v1::Case request;
  request.set_system_id("arm");
  v1::SolveResult result;
  {  // Another description under the taken name: ALREADY_EXISTS, nothing changed.
    v1::Case with = request;
    with.mutable_registration()->set_id("arm");
    *with.mutable_registration()->mutable_system() = apart;
    const grpc::Status status = owner.solve(with, &result);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::ALREADY_EXISTS) << status.error_message();
    EXPECT_NE(status.error_message().find("\"arm\" is registered with another description"),
              std::string::npos)
        << status.error_message();
  }
  {  // The same description again: answered.
    v1::Case with = request;
    with.mutable_registration()->set_id("arm");
    *with.mutable_registration()->mutable_system() = paper;
    EXPECT_TRUE(owner.solve(with, &result).ok());
  }
  const std::vector<std::pair<std::function<void(v1::Case&)>, std::string>> bad = {
      {[&](v1::Case& c) {
         c.mutable_registration()->set_id("other");
         *c.mutable_registration()->mutable_system() = paper;
       },
       "registration.id: \"other\" is not the request's system_id \"arm\""},
      {[&](v1::Case& c) {
         c.clear_system_id();
         *c.mutable_registration()->mutable_system() = paper;
       },
       "registration: goes with a system_id"},
      {[&](v1::Case& c) {
         c.set_system_id("arm2");
         v1::Case broken = paper;
         broken.mutable_robots(0)->mutable_actuation()->set_insertion_mm(-5);
         *c.mutable_registration()->mutable_system() = broken;
       },
       "registration.system.robots[0].actuation.insertion_mm"},
      {[&](v1::Case& c) {
         c.set_system_id("0123456789abcdef0123456789abcdef");
         *c.mutable_registration()->mutable_system() = apart;
       },
       "registration: its description's hash"}};
  for (const auto& [edit, message] : bad) {
    v1::Case with = request;
    edit(with);
    const grpc::Status status = owner.solve(with, &result);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << message;
    EXPECT_EQ(status.error_message().rfind(message, 0), 0u) << status.error_message();
  }
  EXPECT_FALSE(holds(owner, "arm2"));
  // A hash id: the registration under the description's hash.
  ASSERT_TRUE(owner.registerSystem("", apart, &info).ok());
  auto other = start("other");
  Client second(other->clientOptions());
  second.rememberSystem(info.id(), apart);
  v1::Case by_hash;
  by_hash.set_system_id(info.id());
  EXPECT_TRUE(second.solve(by_hash, &result).ok());
}

TEST_F(RegistrationTest, ARestartedReplicaKeepsItsRegistrationsAndServesConfiguredSystems) {
  const fs::path kept = dir_ / "registrations", systems = dir_ / "systems";
  fs::create_directories(systems);
  fs::copy_file(dataFile("paper-apart.json"), systems / "lab.json");
  writeFile(systems / ".hidden.json", "not a case");  // a ConfigMap volume's own entries are skipped
  writeFile(systems / "notes.txt", "not a case either");
  const std::vector<std::string> flags = {"--registrations-dir", kept.string(), "--systems-dir",
                                          systems.string()};
  const v1::Case paper = caseMessage("paper-supportive.json");
  v1::SolveResult before, after;
  {
    auto ccrd = start("first", flags);
    Client client(ccrd->clientOptions());
    v1::SystemInfo info;
    ASSERT_TRUE(client.registerSystem("arm", paper, &info).ok());
    v1::Case request;
    request.set_system_id("arm");
    ASSERT_TRUE(client.solve(request, &before).ok());
    ccrd->process().signal(SIGKILL);  // no chance to save anything at exit
    ASSERT_EQ(ccrd->process().wait(std::chrono::seconds(10)), 128 + SIGKILL);
  }
  auto ccrd = start("second", flags);
  Client client(ccrd->clientOptions());  // knows nothing itself
  v1::Case request;
  request.set_system_id("arm");
  ASSERT_TRUE(client.solve(request, &after).ok()) << ccrd->log();
  EXPECT_EQ(comparableJson(before), comparableJson(after));
  request.set_system_id("lab");
  const grpc::Status lab = client.solve(request, &after);
  EXPECT_TRUE(lab.ok()) << lab.error_message();
  EXPECT_FALSE(holds(client, ".hidden"));
  // A configured system that does not load stops ccrd at start, naming the file.
  writeFile(systems / "broken.json", "{\"robots\": 7}");
  const ProgramRun refused = runProgram(
      dir_, {CCRD_BIN, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--systems-dir", systems.string()});
  EXPECT_NE(refused.status, 0);
  EXPECT_NE(refused.err.find((systems / "broken.json").string()), std::string::npos) << refused.err;
}

TEST_F(RegistrationTest, TheCliSendsItsRegistrationAgainToEveryReplica) {
  std::vector<std::unique_ptr<Ccrd>> replicas;
  for (int i = 0; i < 3; ++i) replicas.push_back(start("cli" + std::to_string(i)));
  const std::string target = listTarget(replicas);
  ::setenv("CCR_STATE_DIR", (dir_ / "state").c_str(), 1);
  const std::string paper = dataFile("paper-supportive.json");
  const ProgramRun registered = runProgram(dir_, {CCR_CLI, "--server", target, "register", "arm", paper});
  ASSERT_EQ(registered.status, 0) << registered.err;
  EXPECT_TRUE(fs::exists(dir_ / "state" / "registered" / "arm.registration"));
  // The by-id request of the paper case's own actuation: the paper case's answer.
  writeFile(dir_ / "by-id.json", "{\"system_id\": \"arm\"}");
  // The same number of shape samples both ways: a by-id request keeps the
  // registered case's own shape_points, where a local solve defaults to 50.
  const ProgramRun local = runProgram(dir_, {CCR_CLI, "solve", paper, "--shape-points", "20"});
  ASSERT_EQ(local.status, 0) << local.err;
  for (int i = 0; i < 6; ++i) {
    const ProgramRun remote = runProgram(
        dir_, {CCR_CLI, "--server", target, "solve", (dir_ / "by-id.json").string(), "--shape-points", "20"});
    ASSERT_EQ(remote.status, 0) << remote.err;
    // The same equilibrium; the work differs where a replica answered from
    // its cache of cold answers (an earlier run asked the same actuation).
    const google::protobuf::Value got = parseJson(remote.out), want = parseJson(local.out);
    for (const char* key : {"converged", "termination", "robots", "couplings"})
      expectJsonNear(want.struct_value().fields().at(key), got.struct_value().fields().at(key), 1e-9,
                     std::string(key) + " of run " + std::to_string(i));
  }
  ::unsetenv("CCR_STATE_DIR");
}

TEST_F(RegistrationTest, ByIdLoadThroughThreeReplicasFailsNothingWhenOneRestarts) {
  // A load test: under a sanitizer the replicas answer a few calls a second
  // and a restarted one may get none before the load ends; the memory
  // safety of the resend path is covered by the other registration tests.
  if (sanitizerBuild())
    GTEST_SKIP() << "Release only (a load through a restart: minutes under the sanitizers)";
  std::vector<std::unique_ptr<Ccrd>> replicas;
  for (int i = 0; i < 3; ++i)
    replicas.push_back(start("load" + std::to_string(i), {"--metrics-listen", "127.0.0.1:0"}));
  const std::string target = listTarget(replicas);
  Process load({CCR_LOAD_BIN, "--server", target, "--case", dataFile("paper-supportive.json"), "--by-id",
                "--rpc", "mixed", "--duration-s", std::to_string(static_cast<int>(20 * slowdown())),
                "--warmup-s", "0", "--concurrency", "8"},
               dir_ / "load.out", dir_ / "load.err");
  // Once the load runs on every replica, replica 1 is killed and started
  // again on its port without the registration (no --registrations-dir):
  // its by-id calls come back NOT_FOUND and are sent again with it.
  auto answered = [](const Ccrd& ccrd) {  // Solve calls answered OK (not the health checks)
    const std::string text = httpGet(ccrd.metricsPort(), "/metrics");
    static const std::regex line(R"(ccrd_requests_total\{([^}]*)\} ([0-9.e+]+))");
    long long total = 0;
    for (std::sregex_iterator it(text.begin(), text.end(), line), end; it != end; ++it) {
      const std::string labels = (*it)[1];
      if (labels.find("rpc=\"Solve\"") != std::string::npos &&
          labels.find("code=\"OK\"") != std::string::npos)
        total += static_cast<long long>(std::stod((*it)[2]));
    }
    return total;
  };
  for (const Clock::time_point until = Clock::now() + std::chrono::seconds(static_cast<int>(20 * slowdown()));
       Clock::now() < until && answered(*replicas[1]) < 20;)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_GE(answered(*replicas[1]), 20) << replicas[1]->log();
  const std::string port = replicas[1]->target().substr(replicas[1]->target().rfind(':') + 1);
  replicas[1]->process().signal(SIGKILL);
  ASSERT_EQ(replicas[1]->process().wait(std::chrono::seconds(10)), 128 + SIGKILL);
  replicas[1] = start("load1-again", {"--listen", "127.0.0.1:" + port, "--metrics-listen", "127.0.0.1:0"});
  ASSERT_TRUE(replicas[1]->ok());
  // The clients dial the port again within their reconnect backoff (at most
  // 2 s): the restarted replica takes its share while the load runs.
  while (load.running() && answered(*replicas[1]) == 0)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_EQ(load.wait(std::chrono::seconds(static_cast<int>(120 * slowdown()))), 0)
      << readFile(dir_ / "load.out") << readFile(dir_ / "load.err");
  const std::string report = readFile(dir_ / "load.out");
  EXPECT_EQ(loadFigure(report, "errors"), 0) << report;
  // The restarted replica served by-id calls: it took the registration from them.
  EXPECT_GT(answered(*replicas[1]), 0) << report << replicas[1]->log();
  Client one(replicas[1]->clientOptions());
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(one.listSystems(&systems).ok());
  EXPECT_GE(systems.systems_size(), 2) << "the default and the load's system";
}

TEST_F(RegistrationTest, AnOpenLoopTheServerCannotKeepUpWithEndsOnTimeAndSaysWhatItDidNotSend) {
  auto ccrd = start("slow");
  // One lane of solves far slower than the schedule (a fine step: about
  // 10 ms a solve against 0.2 ms between requests): nearly all are unsent.
  const v1::Case slow = slowCase(0.008);
  writeFile(dir_ / "slow.json", [&] {
    std::string json;
    google::protobuf::util::JsonPrintOptions options;
    options.preserve_proto_field_names = true;
    EXPECT_TRUE(google::protobuf::util::MessageToJsonString(slow, &json, options).ok());
    return json;
  }());
  const ProgramRun run =
      runProgram(dir_,
                 {CCR_LOAD_BIN, "--server", ccrd->target(), "--case", (dir_ / "slow.json").string(), "--rate",
                  "5000", "--duration-s", "2", "--warmup-s", "0", "--concurrency", "1", "--walk", "random"},
                 std::chrono::seconds(static_cast<int>(90 * slowdown())));
  ASSERT_EQ(run.status, 0) << run.out << run.err;
  const double requests = loadFigure(run.out, "requests"), unsent = loadFigure(run.out, "unsent");
  EXPECT_GT(unsent, 0) << run.out;
  EXPECT_GT(loadFigure(run.out, "late"), 0) << run.out;
  // Every scheduled request of the 2 s at 5000/s is either sent or counted unsent.
  EXPECT_EQ(requests + unsent, 10000) << run.out;
  EXPECT_NE(run.err.find("were not sent"), std::string::npos) << run.err;
}

}  // namespace
}  // namespace ccr::test
