// Several ccrd replicas behind one gRPC target, on loopback: the clients'
// default service config (round_robin, UNAVAILABLE retried) spreads the load
// over every replica, and a replica killed with SIGKILL in the middle of a
// load run fails no request: the calls it had are retried on the others.
#include <regex>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

/// Solve requests a replica answered OK (its ccrd_requests_total), -1 if its
/// metrics cannot be read.
long long solvesAnswered(int metrics_port) {
  const std::string text = httpGet(metrics_port, "/metrics");
  if (text.find("200 OK") == std::string::npos) return -1;
  static const std::regex line(R"(ccrd_requests_total\{([^}]*)\} ([0-9.e+]+))");
  long long total = 0;
  for (std::sregex_iterator it(text.begin(), text.end(), line), end; it != end; ++it) {
    const std::string labels = (*it)[1];
    if (labels.find("rpc=\"Solve\"") != std::string::npos && labels.find("code=\"OK\"") != std::string::npos)
      total += static_cast<long long>(std::stod((*it)[2]));
  }
  return total;
}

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
  startReplicas(3);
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
  startReplicas(3);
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
