// Several ccrd replicas behind one gRPC target, on loopback: the clients'
// default service config (round_robin, UNAVAILABLE retried) spreads the load
// over every replica, and a replica killed with SIGKILL in the middle of a
// load run fails no request: the calls it had are retried on the others.
#include <atomic>
#include <regex>
#include <thread>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

/// Calls of `rpc` a replica answered OK (its ccrd_requests_total), -1 if its
/// metrics cannot be read.
long long answeredOk(int metrics_port, const std::string& rpc) {
  const std::string text = httpGet(metrics_port, "/metrics");
  if (text.find("200 OK") == std::string::npos) return -1;
  static const std::regex line(R"(ccrd_requests_total\{([^}]*)\} ([0-9.e+]+))");
  const std::string rpc_label = "rpc=\"" + rpc + "\"";
  long long total = 0;
  for (std::sregex_iterator it(text.begin(), text.end(), line), end; it != end; ++it) {
    const std::string labels = (*it)[1];
    if (labels.find(rpc_label) != std::string::npos && labels.find("code=\"OK\"") != std::string::npos)
      total += static_cast<long long>(std::stod((*it)[2]));
  }
  return total;
}

long long solvesAnswered(int metrics_port) { return answeredOk(metrics_port, "Solve"); }

/// "ipv4:127.0.0.1:p1,127.0.0.1:p2,...": one target naming every replica.
std::string ipv4Target(const std::vector<std::unique_ptr<Ccrd>>& replicas) {
  std::string target = "ipv4:";
  for (size_t i = 0; i < replicas.size(); ++i) target += (i ? "," : "") + replicas[i]->target();
  return target;
}

class ReplicaTest : public ServerTest {
 protected:
  void startReplicas(int count) {
    for (int i = 0; i < count; ++i) {
      replicas_.push_back(std::make_unique<Ccrd>(
          dir_, std::vector<std::string>{"--metrics-listen", "127.0.0.1:0"}, "replica" + std::to_string(i)));
      ASSERT_TRUE(replicas_.back()->ok());
      ASSERT_GT(replicas_.back()->metricsPort(), 0);
    }
  }
  std::vector<std::unique_ptr<Ccrd>> replicas_;
};

TEST_F(ReplicaTest, RoundRobinSpreadsTheLoadOverEveryReplica) {
  ASSERT_NO_FATAL_FAILURE(startReplicas(3));
  const ProgramRun run = runProgram(
      dir_, {CCR_LOAD_BIN, "--server", ipv4Target(replicas_), "--case", dataFile("paper-supportive.json"),
             "--duration-s", "2", "--warmup-s", "0.2", "--concurrency", "6"});
  ASSERT_EQ(run.status, 0) << run.out << run.err;
  EXPECT_EQ(loadFigure(run.out, "errors"), 0) << run.out;
  std::vector<long long> answered;
  long long total = 0;
  for (const auto& replica : replicas_) {
    answered.push_back(solvesAnswered(replica->metricsPort()));
    ASSERT_GE(answered.back(), 0) << replica->log();
    total += answered.back();
  }
  ASSERT_GT(total, 100) << run.out;
  // round_robin hands calls out in turn; with six lanes of similar calls each
  // replica gets close to a third. A quarter of the total is far from both
  // "all on one" (pick_first, the gRPC default) and chance.
  for (size_t i = 0; i < answered.size(); ++i)
    EXPECT_GT(answered[i], total / 4) << "replica " << i << " answered " << answered[i] << " of " << total;
}

TEST_F(ReplicaTest, KillingOneReplicaUnderLoadFailsNoRequest) {
  ASSERT_NO_FATAL_FAILURE(startReplicas(3));
  Process load({CCR_LOAD_BIN, "--server", ipv4Target(replicas_), "--case", dataFile("paper-supportive.json"),
                "--duration-s", "10", "--warmup-s", "0", "--concurrency", "6"},
               dir_ / "load.out", dir_ / "load.err");
  // Let every replica take a share first, then kill one without warning:
  // its open calls die with the connection (UNAVAILABLE) and are retried.
  const long long before_kill = [&] {
    const Clock::time_point until = Clock::now() + std::chrono::seconds(static_cast<int>(20 * slowdown()));
    long long n = 0;
    while (Clock::now() < until && (n = solvesAnswered(replicas_[1]->metricsPort())) < 50)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    return n;
  }();
  ASSERT_GE(before_kill, 50) << "the replica to be killed got no share of the load";
  std::this_thread::sleep_for(std::chrono::seconds(2));
  replicas_[1]->process().signal(SIGKILL);
  ASSERT_EQ(replicas_[1]->process().wait(std::chrono::seconds(10)), 128 + SIGKILL);
  const long long survivors_at_kill =
      solvesAnswered(replicas_[0]->metricsPort()) + solvesAnswered(replicas_[2]->metricsPort());

  const int status = load.wait(std::chrono::seconds(static_cast<int>(60 * slowdown())));
  const std::string report = readFile(dir_ / "load.out");
  ASSERT_EQ(status, 0) << report << readFile(dir_ / "load.err");
  EXPECT_EQ(loadFigure(report, "errors"), 0) << report;
  EXPECT_GT(loadFigure(report, "requests"), 0) << report;
  // The survivors carried on after the kill.
  const long long survivors_after =
      solvesAnswered(replicas_[0]->metricsPort()) + solvesAnswered(replicas_[2]->metricsPort());
  EXPECT_GT(survivors_after, survivors_at_kill + 100) << report;
}

TEST_F(ReplicaTest, AnIkBatchIsSplitOverTheReplicasAndMergedInOrder) {
  ASSERT_NO_FATAL_FAILURE(startReplicas(3));
  // Reachable targets: the paper pair's operative tip along an insertion and
  // knob trajectory, solved in-process.
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  // 12 in every build: round_robin uses a replica once its connection is up, and
  // 4 calls per block outlast the connecting of all three (6 did not under ASan).
  const int count = 12;
  std::vector<Vec3> tips;
  std::string lines = "# operative tip positions, mm\n";
  for (int i = 0; i < count; ++i) {
    CaseSpec at = paper;
    at.robots[0].actuation.insertion_mm += 1.5 * i;
    at.robots[0].actuation.curvature_per_mm *= 1.0 - 0.02 * i;
    const LibraryAnswer answer = librarySolve(at);
    ASSERT_TRUE(answer.summary.converged) << i;
    const auto& p = answer.result.robots(0).tip().position_mm();
    tips.emplace_back(p[0], p[1], p[2]);
    lines += std::to_string(p[0]) + ", " + std::to_string(p[1]) + ", " + std::to_string(p[2]) + "\n";
  }
  writeFile(dir_ / "targets.csv", lines);
  const std::string target = ipv4Target(replicas_);
  const ProgramRun run =
      runProgram(dir_, {CCR_CLI, "--server", target, "ik", dataFile("paper-supportive.json"), "--targets",
                        (dir_ / "targets.csv").string(), "--shards", "3"});
  ASSERT_EQ(run.status, 0) << run.out << run.err;
  EXPECT_NE(run.out.find("\"targets\": " + std::to_string(count) +
                         ", \"converged\": " + std::to_string(count) + ", \"shards\": 3"),
            std::string::npos)
      << run.out;
  // In target order: the i-th result reaches the i-th target (to_string kept 6 decimals).
  static const std::regex tip_field(R"("tip_position_mm": \[([-0-9.e+]+), ([-0-9.e+]+), ([-0-9.e+]+)\])");
  int i = 0;
  for (std::sregex_iterator it(run.out.begin(), run.out.end(), tip_field), end; it != end; ++it, ++i) {
    ASSERT_LT(i, count);
    const Vec3 tip(std::stod((*it)[1]), std::stod((*it)[2]), std::stod((*it)[3]));
    EXPECT_LT((tip - tips[i]).norm(), 2e-3) << "result " << i;
  }
  EXPECT_EQ(i, count);
  // Every replica took part.
  long long total = 0;
  for (const auto& replica : replicas_) {
    const long long answered = answeredOk(replica->metricsPort(), "InverseKinematics");
    EXPECT_GT(answered, 0) << replica->log();
    total += answered;
  }
  EXPECT_EQ(total, count);

  // Bad batches are usage errors naming what is wrong.
  writeFile(dir_ / "bad.csv", "1, 2, 3\n4, 5\n");
  const std::vector<std::pair<std::vector<std::string>, std::string>> bad = {
      {{"--targets", (dir_ / "bad.csv").string()}, "line 2: has 2 numbers"},
      {{"--targets", (dir_ / "targets.csv").string(), "--shards", "0"}, "--shards"},
      {{"--shards", "2", "--target-position-mm", "1,2,3"}, "--shards: needs --targets FILE"},
      {{"--targets", (dir_ / "none.csv").string()}, "cannot open the file"}};
  for (const auto& [args, message] : bad) {
    std::vector<std::string> argv = {CCR_CLI, "--server", target, "ik", dataFile("paper-supportive.json")};
    argv.insert(argv.end(), args.begin(), args.end());
    const ProgramRun refused = runProgram(dir_, argv);
    EXPECT_EQ(refused.status, 2) << message << ": " << refused.err;
    EXPECT_NE(refused.err.find(message), std::string::npos) << refused.err;
  }
}

TEST_F(ReplicaTest, AWorkspaceCallSplitOverTheReplicasIsTheWholeCallsResult) {
  ASSERT_NO_FATAL_FAILURE(startReplicas(3));
  // 25 samples, 13 of them without an equilibrium (paper-apart.json: the
  // supportive base 200 mm further out): tips, unanswered samples, bounds and
  // hull volume of the split call are the in-process call's, bit for bit.
  const std::vector<std::string> args = {"workspace", dataFile("paper-apart.json"),
                                         "--samples", "25",
                                         "--vary",    "operative.insertion_mm,supportive.insertion_mm"};
  std::vector<std::string> local = {CCR_CLI}, split = {CCR_CLI, "--server", ipv4Target(replicas_)};
  local.insert(local.end(), args.begin(), args.end());
  split.insert(split.end(), args.begin(), args.end());
  local.insert(local.end(), {"--csv", (dir_ / "local.csv").string()});
  split.insert(split.end(), {"--shards", "4", "--csv", (dir_ / "split.csv").string()});
  const ProgramRun l = runProgram(dir_, local), r = runProgram(dir_, split);
  ASSERT_EQ(l.status, 0) << l.err;
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(l.out.find("\"unanswered\": [{"), std::string::npos) << l.out;
  expectJsonNear(withoutTimes(parseJson(l.out)), withoutTimes(parseJson(r.out)), 0.0, "split workspace");
  EXPECT_EQ(readFile(dir_ / "split.csv"), readFile(dir_ / "local.csv"));
  // Every replica took a part (counted when gRPC releases the call, which
  // may come just after the client has its answer: scraped until it shows).
  for (const auto& replica : replicas_) {
    long long parts = 0;
    for (const Clock::time_point until = Clock::now() + std::chrono::seconds(5);
         Clock::now() < until && (parts = answeredOk(replica->metricsPort(), "Workspace")) <= 0;)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    EXPECT_GT(parts, 0) << replica->log();
  }
  // A split needs cold answers; a part's bounds are checked by the server.
  std::vector<std::string> follow = split;
  follow.insert(follow.end(), {"--answer", "follow-path"});
  const ProgramRun refused = runProgram(dir_, follow);
  EXPECT_EQ(refused.status, 2) << refused.err;
  EXPECT_NE(refused.err.find("--shards: needs --answer cold"), std::string::npos) << refused.err;
  Client client(replicas_[0]->clientOptions());
  v1::WorkspaceRequest part;
  *part.mutable_problem() = caseMessage("paper-supportive.json");
  part.set_samples(10);
  part.set_first_sample(10);
  v1::WorkspaceResult result;
  const grpc::Status bad = client.workspace(part, &result);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(bad.error_message().rfind("first_sample: 10 is outside [0, 10)", 0), 0u) << bad.error_message();
}

/// Counts how often a channel leaves READY while `run` goes on (gRPC reports
/// every change of its connectivity state; none is missed).
class ReadyDepartures {
 public:
  explicit ReadyDepartures(std::shared_ptr<grpc::Channel> channel)
      : channel_(std::move(channel)), watcher_([this] { watch(); }) {}
  ~ReadyDepartures() {
    stop_ = true;
    watcher_.join();
  }
  int count() const { return departures_.load(); }

 private:
  void watch() {
    grpc_connectivity_state state = channel_->GetState(false);
    bool was_ready = false;
    while (!stop_) {
      if (state == GRPC_CHANNEL_READY) was_ready = true;
      if (channel_->WaitForStateChange(state,
                                       std::chrono::system_clock::now() + std::chrono::milliseconds(50))) {
        const grpc_connectivity_state next = channel_->GetState(false);
        if (was_ready && state == GRPC_CHANNEL_READY && next != GRPC_CHANNEL_READY) ++departures_;
        state = next;
      }
    }
  }
  std::shared_ptr<grpc::Channel> channel_;
  std::atomic<bool> stop_{false};
  std::atomic<int> departures_{0};
  std::thread watcher_;
};

/// Solves the default system for `duration` on one client's own connection: failed calls,
/// and how often the connection went away under them.
std::pair<int, int> solveThroughAgeing(const Ccrd& ccrd, std::chrono::milliseconds duration) {
  ClientOptions options = ccrd.clientOptions();
  options.dedicated_connection = true;
  Client client(options);
  v1::Case request;
  request.set_system_id("default");
  v1::SolveResult result;
  EXPECT_TRUE(client.solve(request, &result).ok());  // connected before watching
  int failed = 0;
  int departures = 0;
  {
    ReadyDepartures watch(client.channel());
    const Clock::time_point until = Clock::now() + duration;
    for (int i = 0; Clock::now() < until; ++i) {
      const grpc::Status status = client.solve(request, &result);
      if (!status.ok()) {
        ++failed;
        ADD_FAILURE() << "call " << i << ": " << status.error_message();
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    departures = watch.count();
  }
  return {failed, departures};
}

TEST_F(ServerTest, OldConnectionsAreClosedWithNoFailedCall) {
  // Connections age by the clock, whatever the calls cost: 1.5 s in every build.
  const auto duration = std::chrono::milliseconds(1500);
  {  // With an age limit of 250 ms the connection is replaced several times.
    Ccrd ccrd(dir_, {"--max-connection-age-ms", "250", "--max-connection-age-grace-ms", "5000"}, "ageing");
    ASSERT_TRUE(ccrd.ok());
    const auto [failed, departures] = solveThroughAgeing(ccrd, duration);
    EXPECT_EQ(failed, 0);
    EXPECT_GE(departures, 2) << "the connection should have been closed by age at least twice";
  }
  {  // Without it the connection stays (the watch sees departures only when they happen).
    Ccrd ccrd(dir_, {}, "lasting");
    ASSERT_TRUE(ccrd.ok());
    const auto [failed, departures] = solveThroughAgeing(ccrd, duration);
    EXPECT_EQ(failed, 0);
    EXPECT_EQ(departures, 0);
  }
}

TEST_F(ServerTest, ABadServiceConfigIsAUsageErrorNamingTheFlag) {
  const ProgramRun cli = runProgram(dir_, {CCR_CLI, "--server", "127.0.0.1:1", "--service-config",
                                           "{\"loadBalancingConfig\": 7}", "health"});
  EXPECT_EQ(cli.status, 2) << cli.out << cli.err;
  EXPECT_NE(cli.err.find("--service-config"), std::string::npos) << cli.err;
  const ProgramRun missing =
      runProgram(dir_, {CCR_LOAD_BIN, "--server", "127.0.0.1:1", "--rpc", "health", "--duration-s", "1",
                        "--concurrency", "1", "--service-config", "@" + (dir_ / "absent.json").string()});
  EXPECT_EQ(missing.status, 2) << missing.out << missing.err;
  EXPECT_NE(missing.err.find("--service-config " + (dir_ / "absent.json").string()), std::string::npos)
      << missing.err;
}

TEST_F(ServerTest, AServiceConfigFromAFileIsUsed) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  writeFile(dir_ / "pick_first.json", R"({"loadBalancingConfig": [{"pick_first": {}}]})");
  const ProgramRun run = runProgram(dir_, {CCR_CLI, "--server", "dns:///" + ccrd.target(), "--service-config",
                                           "@" + (dir_ / "pick_first.json").string(), "health"});
  EXPECT_EQ(run.status, 0) << run.out << run.err;
  EXPECT_NE(run.out.find("SERVING"), std::string::npos) << run.out;
}

}  // namespace
}  // namespace ccr::test
