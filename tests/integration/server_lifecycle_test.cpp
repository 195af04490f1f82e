// ccrd's life as a process: a deadline or a cancellation stops the solve on
// the server (ccrd counts it stopped, the worker is free long before the
// solve would have ended; the stop latency is printed, not asserted), the
// admission limit fails fast with RESOURCE_EXHAUSTED, SIGTERM
// drains with no failed in-flight request and saves the cache, the cache
// survives a restart, a corrupt or foreign cache file is ignored, and TLS /
// mutual TLS with throwaway certificates made by openssl.
#include <algorithm>
#include <atomic>
#include <future>
#include <limits>
#include <sstream>
#include <string>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

double msSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

/// A cheap request for a one-worker server: how long until the worker is free.
double probeMs(Client& client) {
  v1::Case request;
  request.set_system_id("default");
  v1::SolveResult result;
  const Clock::time_point start = Clock::now();
  EXPECT_TRUE(client.solve(request, &result).ok());
  return msSince(start);
}

/// ccrd_requests_total{rpc="Solve", code="<code>"} on a metrics page (0 if absent).
double solveRequests(const std::string& metrics, const std::string& code) {
  std::istringstream lines(metrics);
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("ccrd_requests_total{", 0) != 0) continue;
    const size_t close = line.find('}');
    const std::string labels = line.substr(0, close);
    if (close == std::string::npos || labels.find("rpc=\"Solve\"") == std::string::npos ||
        labels.find("code=\"" + code + "\"") == std::string::npos)
      continue;
    return std::stod(line.substr(close + 1));
  }
  return 0.0;
}

/// A slow solve stopped by `stop(ccrd, slow_case)` (which returns the status
/// the client saw) must really stop on the server, not merely be abandoned by
/// the client:
/// - ccrd counts the request under `expected`: its solver returned "stopped".
///   A solver that ignored the stop would finish the solve and count it OK.
/// - the only worker then serves the next request, and long before the
///   uncancelled solve would have ended: within half of its measured time.
/// How soon (the stop latency: the probe's time beyond a probe alone) is
/// printed as a measurement, not asserted: the solver polls every few ms, but
/// on a loaded 2-core machine scheduling alone can add tens of ms.
template <typename Stop>
void expectTheSolveStops(const fs::path& dir, Stop stop, grpc::StatusCode expected,
                         const std::string& expected_name) {
  // No cache: every slow solve is cold (the assembly path) and a probe is a
  // cold solve of the default system (~1 ms in Release).
  Ccrd ccrd(dir, {"--workers", "1", "--cache-max-entries", "0", "--metrics-listen", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  std::vector<double> probes;
  for (int i = 0; i < 5; ++i) probes.push_back(probeMs(client));
  std::sort(probes.begin(), probes.end());
  const double baseline = probes[2];
  // Steps 5000 times finer than the default: ~180 ms per solve in Release
  // (seconds under the sanitizers, whose stops come 20 times later too),
  // polled every few ms (the solver looks at the cancel flag and the
  // deadline between LM iterations and after every fresh Jacobian). The
  // first solve also touches the workspace's buffers, so the second is the
  // one timed, like the stopped ones: the case with shorter insertions.
  const v1::Case slow = slowCase(0.0005);
  v1::SolveResult unused;
  ASSERT_TRUE(client.solve(shifted(slow, -1.0), &unused).ok());
  const Clock::time_point start = Clock::now();
  ASSERT_TRUE(client.solve(shifted(slow, -2.0), &unused).ok());
  const double full_ms = msSince(start);
  constexpr int kAttempts = 3;
  for (int attempt = 0; attempt < kAttempts; ++attempt) {
    const grpc::Status status = stop(ccrd, shifted(slow, -3.0 - attempt));
    EXPECT_EQ(status.error_code(), expected) << status.error_message();
    const double probe = probeMs(client);
    std::cout << "slow solve " << full_ms << " ms uncancelled; stop latency " << probe - baseline
              << " ms (the worker answered a probe " << probe
              << " ms after the stop; a probe alone: " << baseline << " ms)\n";
    EXPECT_LT(probe, 0.5 * full_ms) << "the worker was busy as if the solve had run on";
  }
  // What ccrd itself counted (recorded as each call finishes: wait for all).
  const double ok_expected = 5 + 2 + kAttempts;
  std::string metrics;
  const Clock::time_point until = Clock::now() + std::chrono::seconds(static_cast<int>(30 * slowdown()));
  for (;;) {
    metrics = httpGet(ccrd.metricsPort(), "/metrics");
    const double counted = solveRequests(metrics, "OK") + solveRequests(metrics, expected_name);
    if (counted >= ok_expected + kAttempts || Clock::now() >= until) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(solveRequests(metrics, expected_name), kAttempts) << "ccrd did not stop the solves:\n" << metrics;
  EXPECT_EQ(solveRequests(metrics, "OK"), ok_expected) << metrics;
  EXPECT_TRUE(ccrd.process().running());
}

TEST_F(ServerTest, AnExpiredDeadlineStopsTheSolveOnTheServer) {
  expectTheSolveStops(
      dir_,
      [](Ccrd& ccrd, const v1::Case& slow) {
        ClientOptions options = ccrd.clientOptions();
        options.timeout = std::chrono::milliseconds(static_cast<int>(50 * slowdown()));
        Client client(options);
        v1::SolveResult result;
        return client.solve(slow, &result);
      },
      grpc::StatusCode::DEADLINE_EXCEEDED, "DEADLINE_EXCEEDED");
}

TEST_F(ServerTest, ACancelledRequestStopsItsSolveOnTheServer) {
  expectTheSolveStops(
      dir_,
      [](Ccrd& ccrd, const v1::Case& slow) {
        Client client(ccrd.clientOptions());
        grpc::ClientContext context;
        v1::SolveResult result;
        auto call =
            std::async(std::launch::async, [&] { return client.stub().Solve(&context, slow, &result); });
        std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(50 * slowdown())));
        context.TryCancel();
        return call.get();
      },
      grpc::StatusCode::CANCELLED, "CANCELLED");
}

TEST_F(ServerTest, PastTheInFlightLimitRequestsFailFastWithResourceExhausted) {
  Ccrd ccrd(dir_, {"--workers", "1", "--max-in-flight", "2", "--cache-max-entries", "0", "--metrics-listen",
                   "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  constexpr int kRequests = 6;
  std::vector<grpc::Status> statuses(kRequests);
  std::vector<double> latency_ms(kRequests);
  std::atomic<bool> go{false};
  std::vector<std::thread> threads;
  for (int i = 0; i < kRequests; ++i) {
    threads.emplace_back([&, i] {
      Client client(ccrd.clientOptions());
      std::string ignored;
      client.health("", &ignored);  // connected before the race starts
      while (!go.load()) std::this_thread::yield();
      v1::SolveResult result;
      const Clock::time_point start = Clock::now();
      // ~180 ms each on the one worker (seconds under the sanitizers).
      statuses[i] = client.solve(shifted(slowCase(0.0005), -1.0 * i), &result);
      latency_ms[i] = msSince(start);
    });
  }
  go.store(true);
  for (auto& t : threads) t.join();
  // A refusal does not wait for a worker: it comes back before any admitted
  // request, each of which had a whole solve to wait for. (Compared with the
  // solves rather than with a fixed bound, so that a loaded host slows both.)
  double fastest_ok_ms = std::numeric_limits<double>::infinity();
  for (int i = 0; i < kRequests; ++i)
    if (statuses[i].ok()) fastest_ok_ms = std::min(fastest_ok_ms, latency_ms[i]);
  int ok = 0, rejected = 0;
  for (int i = 0; i < kRequests; ++i) {
    if (statuses[i].ok()) {
      ++ok;
    } else {
      EXPECT_EQ(statuses[i].error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
          << statuses[i].error_message();
      EXPECT_NE(statuses[i].error_message().find("--max-in-flight"), std::string::npos);
      EXPECT_LT(latency_ms[i], fastest_ok_ms) << "a refusal must not wait for a worker";
      ++rejected;
    }
  }
  EXPECT_GE(ok, 1);
  EXPECT_LE(ok, 4);  // two at a time; a third may get in once the first is done
  EXPECT_GE(rejected, 2);
  const std::string metrics = httpGet(ccrd.metricsPort(), "/metrics");
  EXPECT_NE(metrics.find("ccrd_rejected_total{rpc=\"Solve\"} " + std::to_string(rejected)), std::string::npos)
      << metrics;
}

TEST_F(ServerTest, SigtermDrainsInFlightRequestsThenSavesTheCache) {
  const fs::path cache = dir_ / "cache.bin";
  Ccrd ccrd(dir_, {"--workers", "2", "--cache-file", cache.string(), "--shutdown-grace-ms", "400"});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  constexpr int kInFlight = 4;
  std::vector<grpc::Status> statuses(kInFlight);
  std::vector<std::thread> threads;
  for (int i = 0; i < kInFlight; ++i) {
    threads.emplace_back([&, i] {
      v1::SolveResult result;
      statuses[i] = client.solve(shifted(slowCase(0.0025), -1.0 * i), &result);  // ~2 x 40 ms on 2 workers
    });
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(40 * slowdown())));
  ccrd.process().signal(SIGTERM);
  // Health says NOT_SERVING during the grace period...
  std::string health = "SERVING";
  const Clock::time_point until = Clock::now() + std::chrono::milliseconds(300);
  while (health == "SERVING" && Clock::now() < until) {
    Client probe(ccrd.clientOptions());
    if (!probe.health("", &health).ok()) break;
  }
  EXPECT_EQ(health, "NOT_SERVING");
  // ...and every request in flight when it came finishes.
  for (auto& t : threads) t.join();
  for (int i = 0; i < kInFlight; ++i)
    EXPECT_TRUE(statuses[i].ok()) << i << ": " << statuses[i].error_message();
  EXPECT_EQ(ccrd.process().wait(std::chrono::seconds(60)), 0) << ccrd.log();
  const std::string log = ccrd.log();
  EXPECT_NE(log.find("SIGTERM: draining"), std::string::npos) << log;
  EXPECT_NE(log.find("entries saved to"), std::string::npos) << log;
  EXPECT_GT(fs::file_size(cache), 0u);
}

TEST_F(ServerTest, TheWarmStartCacheSurvivesARestart) {
  const fs::path cache = dir_ / "cache.bin";
  const v1::Case paper = caseMessage("paper-supportive.json");
  {
    Ccrd ccrd(dir_, {"--cache-file", cache.string()}, "first");
    ASSERT_TRUE(ccrd.ok());
    Client client(ccrd.clientOptions());
    v1::SolveResult result;
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(client.solve(shifted(paper, -1.0 * i), &result).ok());
    ASSERT_EQ(ccrd.stop(), 0) << ccrd.log();
    EXPECT_NE(ccrd.log().find("3 entries saved"), std::string::npos) << ccrd.log();
  }
  Ccrd ccrd(dir_, {"--cache-file", cache.string()}, "second");
  ASSERT_TRUE(ccrd.ok());
  EXPECT_NE(ccrd.log().find("warm-start cache: 3 entries from"), std::string::npos) << ccrd.log();
  Client client(ccrd.clientOptions());
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(client.listSystems(&systems).ok());
  EXPECT_EQ(systems.systems(0).cached_solutions(), 3);  // the paper's case is the built-in default system
  v1::SolveResult result;
  ASSERT_TRUE(client.solve(shifted(paper, -1.0), &result).ok());
  EXPECT_TRUE(result.warm_start().warm_started());
  EXPECT_EQ(result.warm_start().distance(), 0.0);
  expectSameEquilibrium(librarySolve(caseFromProto(shifted(paper, -1.0))).result, result, 1e-6,
                        "after restart");
}

TEST_F(ServerTest, ACorruptOrForeignCacheFileIsReportedAndIgnored) {
  const fs::path cache = dir_ / "cache.bin";
  const v1::Case paper = caseMessage("paper-supportive.json");
  // A real cache file, then broken two ways.
  {
    Ccrd ccrd(dir_, {"--cache-file", cache.string()}, "writer");
    ASSERT_TRUE(ccrd.ok());
    Client client(ccrd.clientOptions());
    v1::SolveResult result;
    ASSERT_TRUE(client.solve(paper, &result).ok());
    ASSERT_EQ(ccrd.stop(), 0);
  }
  const std::string bytes = readFile(cache);
  ASSERT_GT(bytes.size(), 100u);
  const std::vector<std::pair<std::string, std::string>> broken = {
      {bytes.substr(0, bytes.size() / 2), "checksum"},
      {"{\"not\": \"a cache\"}", "not a ccrd warm-start cache"},
  };
  int n = 0;
  for (const auto& [content, why] : broken) {
    writeFile(cache, content);
    Ccrd ccrd(dir_, {"--cache-file", cache.string()}, "reader" + std::to_string(n++));
    ASSERT_TRUE(ccrd.ok()) << why;
    const std::string log = ccrd.log();
    EXPECT_NE(log.find("ignored"), std::string::npos) << log;
    EXPECT_NE(log.find(why), std::string::npos) << log;
    Client client(ccrd.clientOptions());
    v1::SolveResult result;
    ASSERT_TRUE(client.solve(paper, &result).ok());
    EXPECT_FALSE(result.warm_start().warm_started());
    EXPECT_TRUE(result.converged());
    // Shutdown replaces the bad file with a good one.
    ASSERT_EQ(ccrd.stop(), 0) << ccrd.log();
  }
  Ccrd ccrd(dir_, {"--cache-file", cache.string()}, "final");
  ASSERT_TRUE(ccrd.ok());
  EXPECT_NE(ccrd.log().find("1 entries from"), std::string::npos) << ccrd.log();
}

TEST_F(ServerTest, TlsAndMutualTlsHandshakes) {
  if (!fs::exists("/usr/bin/openssl")) GTEST_SKIP() << "no /usr/bin/openssl to make a certificate";
  makeCertificate(dir_, "server", "localhost");
  makeCertificate(dir_, "client", "ccr-test-client");
  makeCertificate(dir_, "stranger", "someone-else");
  const std::string server_pem = (dir_ / "server.pem").string(), server_key = (dir_ / "server.key").string();
  const std::string client_pem = (dir_ / "client.pem").string(), client_key = (dir_ / "client.key").string();
  auto check = [](ClientOptions options, bool expect_ok, const std::string& what) {
    options.timeout = std::chrono::milliseconds(static_cast<int>(5000 * slowdown()));
    Client client(options);
    std::string health;
    const grpc::Status status = client.health("", &health);
    EXPECT_EQ(status.ok(), expect_ok) << what << ": " << status.error_message();
    if (expect_ok) {
      EXPECT_EQ(health, "SERVING");
      v1::Case request;
      request.set_system_id("default");
      v1::SolveResult result;
      EXPECT_TRUE(client.solve(request, &result).ok()) << what;
    }
  };
  {
    Ccrd ccrd(dir_, {"--tls-cert", server_pem, "--tls-key", server_key}, "tls");
    ASSERT_TRUE(ccrd.ok());
    EXPECT_NE(ccrd.log().find("(TLS)"), std::string::npos) << ccrd.log();
    ClientOptions trusted = ccrd.clientOptions();
    trusted.tls_ca_file = server_pem;
    check(trusted, true, "TLS, trusting the server's certificate");
    check(ccrd.clientOptions(), false, "plaintext to a TLS server");
    ClientOptions distrusting = ccrd.clientOptions();
    distrusting.tls_ca_file = (dir_ / "stranger.pem").string();
    check(distrusting, false, "TLS, trusting another CA");
    const ProgramRun cli =
        runProgram(dir_, {CCR_CLI, "--server", ccrd.target(), "--tls-ca", server_pem, "health"});
    EXPECT_EQ(cli.status, 0) << cli.err;
  }
  {
    Ccrd ccrd(dir_, {"--tls-cert", server_pem, "--tls-key", server_key, "--tls-client-ca", client_pem},
              "mtls");
    ASSERT_TRUE(ccrd.ok());
    ClientOptions with_certificate = ccrd.clientOptions();
    with_certificate.tls_ca_file = server_pem;
    with_certificate.tls_cert_file = client_pem;
    with_certificate.tls_key_file = client_key;
    check(with_certificate, true, "mTLS with the client certificate");
    ClientOptions without = ccrd.clientOptions();
    without.tls_ca_file = server_pem;
    check(without, false, "mTLS without a client certificate");
    ClientOptions stranger = with_certificate;
    stranger.tls_cert_file = (dir_ / "stranger.pem").string();
    stranger.tls_key_file = (dir_ / "stranger.key").string();
    check(stranger, false, "mTLS with a certificate the server's CA did not sign");
  }
}

TEST_F(ServerTest, BadConfigurationExitsWithTwoAndHelpExplainsTheFlags) {
  const ProgramRun help = runProgram(dir_, {CCRD_BIN, "--help"});
  EXPECT_EQ(help.status, 0);
  for (const char* flag :
       {"--listen", "--metrics-listen", "--config", "--workers", "--max-in-flight", "--cache-file",
        "--tls-cert", "--tls-client-ca", "--drain-timeout-s", "127.0.0.1:50051"})
    EXPECT_NE(help.out.find(flag), std::string::npos) << flag;
  // Each flag's entry starts a line of its own (a missing "\n" once ran
  // --default-system into the end of another flag's text).
  std::istringstream lines(help.out);
  for (std::string line; std::getline(lines, line);)
    EXPECT_EQ(line.find("  --", 1), std::string::npos) << "two entries on one line: " << line;
  const ProgramRun unknown = runProgram(dir_, {CCRD_BIN, "--no-such-flag", "1"});
  EXPECT_EQ(unknown.status, 2);
  EXPECT_NE(unknown.err.find("unknown option --no-such-flag"), std::string::npos) << unknown.err;
  const ProgramRun key_only = runProgram(dir_, {CCRD_BIN, "--tls-key", "x.key"});
  EXPECT_EQ(key_only.status, 2);
  // The config file: the same names in snake_case; flags override it.
  writeFile(dir_ / "config.json", "{\"max_in_flight\": 7, \"workers\": 1, \"reflection\": false}");
  Ccrd ccrd(dir_, {"--config", (dir_ / "config.json").string(), "--max-in-flight", "9"});
  ASSERT_TRUE(ccrd.ok());
  EXPECT_NE(ccrd.log().find("1 workers, in-flight limit 9"), std::string::npos) << ccrd.log();
  writeFile(dir_ / "bad.json", "{\"max_in_flight\": \"lots\"}");
  const ProgramRun bad = runProgram(dir_, {CCRD_BIN, "--config", (dir_ / "bad.json").string()});
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("bad.json"), std::string::npos) << bad.err;
  // A key given twice would silently keep the last; an unknown key is named
  // (a ccrd that started anyway is stopped after 20 s).
  writeFile(dir_ / "twice.json", "{\"workers\": 1, \"max_in_flight\": 7, \"workers\": 2}");
  const ProgramRun twice =
      runProgram(dir_, {CCRD_BIN, "--config", (dir_ / "twice.json").string()}, std::chrono::seconds(20));
  EXPECT_EQ(twice.status, 2);
  EXPECT_NE(twice.err.find("workers: duplicate key"), std::string::npos) << twice.err;
  writeFile(dir_ / "typo.json", "{\"worker\": 1, \"max_inflight\": 7}");
  const ProgramRun typo =
      runProgram(dir_, {CCRD_BIN, "--config", (dir_ / "typo.json").string()}, std::chrono::seconds(20));
  EXPECT_EQ(typo.status, 2);
  EXPECT_NE(typo.err.find("worker: unknown field (not part of the ccrd config)"), std::string::npos)
      << typo.err;
}

}  // namespace
}  // namespace ccr::test
