// Faults under load, on loopback: kill -9 then a restart (clients recover,
// the cache file is intact), SIGTERM (no request in flight fails), SIGTERM of
// one replica of three (no request fails at all), and overload at three times
// capacity (the excess is refused at once with RESOURCE_EXHAUSTED while the
// admitted calls keep their latency).
#include <atomic>
#include <mutex>
#include <regex>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

/// Threads calling Solve on the default system, each along its own insertion
/// walk, as a planning tool would; every call's start, end and status kept.
class SolveLoop {
 public:
  struct Call {
    Clock::time_point start, end;
    grpc::StatusCode code;
  };

  SolveLoop(const ClientOptions& options, int threads) {
    const CaseSpec spec = loadCaseFile(dataFile("paper-supportive.json"));
    const std::vector<Actuation> nominal = System::build(spec).nominalActuation();
    for (int t = 0; t < threads; ++t) {
      threads_.emplace_back([this, options, nominal, t] {
        Client client(options);
        std::vector<Call> calls;
        for (long k = 0; !stop_.load(); ++k) {
          std::vector<Actuation> q = nominal;
          q[0].insertion_mm += 5.0 * std::sin(0.02 * static_cast<double>(k) + t);
          v1::SolveResult result;
          Call call;
          call.start = Clock::now();
          call.code = client.solveRegistered("default", q, &result).error_code();
          call.end = Clock::now();
          calls.push_back(call);
          // A failed call is tried again a little later, not in a busy loop.
          if (call.code != grpc::StatusCode::OK) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        std::lock_guard lock(mutex_);
        calls_.insert(calls_.end(), calls.begin(), calls.end());
      });
    }
  }
  ~SolveLoop() { stop(); }

  const std::vector<Call>& stop() {
    stop_ = true;
    for (std::thread& t : threads_)
      if (t.joinable()) t.join();
    return calls_;
  }

 private:
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::vector<Call> calls_;
};

ClientOptions optionsFor(const std::string& target) {
  ClientOptions o;
  o.target = target;
  o.timeout = std::chrono::milliseconds(static_cast<int>(30000 * slowdown()));
  return o;
}

/// "N entries saved to" / "N entries from" in a ccrd log (-1 if absent).
long long cacheEntriesLogged(const std::string& log, const std::string& what) {
  std::smatch match;
  return std::regex_search(log, match, std::regex("warm-start cache: ([0-9]+) entries " + what))
             ? std::stoll(match[1])
             : -1;
}

void sleepFor(double seconds) {
  std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(1000 * seconds)));
}

/// How long a load phase runs: longer under the sanitizers (calls are slower
/// there), but at most 4 times as long; the phases need calls in flight, not
/// as many calls as a Release run makes (a 20-fold phase took 30 s).
double phase(double seconds) { return seconds * std::min(slowdown(), 4.0); }

TEST_F(ServerTest, KillNineUnderLoadThenARestartClientsRecoverAndTheCacheFileIsIntact) {
  const fs::path cache = dir_ / "warm-cache.bin";
  int port = 0;
  long long saved = 0;
  {  // A first run leaves a cache file, as a lab server would after a clean stop.
    Ccrd first(dir_, {"--cache-file", cache.string()}, "first");
    ASSERT_TRUE(first.ok());
    port = std::stoi(first.target().substr(first.target().rfind(':') + 1));
    {
      SolveLoop warmup(first.clientOptions(), 2);
      sleepFor(1.0);
    }
    ASSERT_EQ(first.stop(), 0);
    saved = cacheEntriesLogged(first.log(), "saved to");
    ASSERT_GT(saved, 0) << first.log();
  }
  const std::string saved_bytes = readFile(cache);
  const std::string address = "127.0.0.1:" + std::to_string(port);

  auto second = std::make_unique<Ccrd>(
      dir_, std::vector<std::string>{"--listen", address, "--cache-file", cache.string()}, "second");
  ASSERT_TRUE(second->ok());
  EXPECT_EQ(cacheEntriesLogged(second->log(), "from"), saved) << second->log();
  SolveLoop load(optionsFor(address), 3);
  sleepFor(phase(1.0));
  second->process().signal(SIGKILL);
  ASSERT_EQ(second->process().wait(std::chrono::seconds(10)), 128 + SIGKILL);
  const Clock::time_point killed = Clock::now();
  // The kill left the file as the clean stop wrote it (ccrd writes it only at
  // shutdown, atomically); no half-written temporary file lies beside it.
  EXPECT_EQ(readFile(cache), saved_bytes);
  sleepFor(0.5);

  Ccrd third(dir_, {"--listen", address, "--cache-file", cache.string()}, "third");
  ASSERT_TRUE(third.ok()) << third.log();
  const Clock::time_point restarted = Clock::now();
  EXPECT_EQ(cacheEntriesLogged(third.log(), "from"), saved) << third.log();
  sleepFor(phase(3.0));
  const std::vector<SolveLoop::Call>& calls = load.stop();

  long long before_kill_ok = 0, after_restart_ok = 0, late_failures = 0, other_failures = 0;
  // The clients' reconnect backoff is at most 2 s (ccr_client.cpp).
  const Clock::time_point recovered_by = restarted + std::chrono::milliseconds(2500);
  for (const SolveLoop::Call& c : calls) {
    const bool ok = c.code == grpc::StatusCode::OK;
    if (ok && c.end < killed) ++before_kill_ok;
    if (ok && c.start > restarted) ++after_restart_ok;
    if (!ok && c.start > recovered_by) ++late_failures;
    if (!ok && c.code != grpc::StatusCode::UNAVAILABLE) ++other_failures;
  }
  EXPECT_GT(before_kill_ok, 10);
  EXPECT_GT(after_restart_ok, 10) << "the clients did not recover after the restart";
  EXPECT_EQ(late_failures, 0) << "calls still failing 2.5 s after the restart";
  EXPECT_EQ(other_failures, 0) << "the outage must show as UNAVAILABLE only";
  EXPECT_EQ(third.stop(), 0);
}

TEST_F(ServerTest, SigtermUnderLoadFailsNoRequestInFlight) {
  // --shutdown-grace-ms: a call already sent when the signal lands is still
  // admitted, then drained; only calls begun after it may be refused.
  Ccrd ccrd(dir_, {"--shutdown-grace-ms", "300"});
  ASSERT_TRUE(ccrd.ok());
  SolveLoop load(ccrd.clientOptions(), 4);
  sleepFor(phase(1.5));
  const Clock::time_point signalled = Clock::now();
  ccrd.process().signal(SIGTERM);
  const int status = ccrd.process().wait(std::chrono::seconds(static_cast<int>(60 * slowdown())));
  const std::vector<SolveLoop::Call>& calls = load.stop();
  EXPECT_EQ(status, 0) << ccrd.log();
  long long in_flight_or_earlier = 0, failed_in_flight = 0, failed_other_code = 0;
  for (const SolveLoop::Call& c : calls) {
    if (c.start < signalled) {
      ++in_flight_or_earlier;
      if (c.code != grpc::StatusCode::OK) ++failed_in_flight;
    } else if (c.code != grpc::StatusCode::OK && c.code != grpc::StatusCode::UNAVAILABLE) {
      ++failed_other_code;
    }
  }
  EXPECT_GT(in_flight_or_earlier, 20);
  EXPECT_EQ(failed_in_flight, 0) << "calls begun before SIGTERM failed";
  EXPECT_EQ(failed_other_code, 0) << "calls after SIGTERM may only be refused UNAVAILABLE";
}

TEST_F(ServerTest, SigtermOfOneReplicaOfThreeUnderLoadFailsNoRequest) {
  std::vector<std::unique_ptr<Ccrd>> replicas;
  std::string target = "ipv4:";
  for (int i = 0; i < 3; ++i) {
    replicas.push_back(
        std::make_unique<Ccrd>(dir_, std::vector<std::string>{}, "replica" + std::to_string(i)));
    ASSERT_TRUE(replicas.back()->ok());
    target += (i ? "," : "") + replicas.back()->target();
  }
  SolveLoop load(optionsFor(target), 4);
  sleepFor(phase(1.5));
  EXPECT_EQ(replicas[1]->stop(), 0);  // the drain: NOT_SERVING, then refusals, then exit
  sleepFor(phase(1.5));
  const std::vector<SolveLoop::Call>& calls = load.stop();
  long long failed = 0;
  for (const SolveLoop::Call& c : calls) failed += c.code != grpc::StatusCode::OK;
  EXPECT_GT(calls.size(), 100u);
  EXPECT_EQ(failed, 0) << "of " << calls.size() << " calls (health-checked round_robin with retries)";
}

TEST_F(ServerTest, OverloadAtThreeTimesCapacityIsRefusedFastAndTheAdmittedKeepTheirLatency) {
  // Cold solves of a fine path step (each a millisecond or more) on two workers,
  // at most 16 admitted at once: the client can offer three times what the
  // server does without being the bottleneck itself.
  CaseSpec spec = loadCaseFile(dataFile("paper-supportive.json"));
  // Under the sanitizers the solver runs 10-30 times slower: a coarser step
  // keeps each solve at a few tens of milliseconds there too.
  spec.solver.max_step_mm = sanitizerBuild() ? 0.25 : 0.02;
  const fs::path slow_case = dir_ / "slow.json";
  writeFile(slow_case, caseToJson(spec));
  Ccrd ccrd(dir_, {"--workers", "2", "--max-in-flight", "16", "--cache-max-entries", "0"});
  ASSERT_TRUE(ccrd.ok());
  const std::vector<std::string> common = {CCR_LOAD_BIN,       "--server",   ccrd.target(), "--case",
                                           slow_case.string(), "--warmup-s", "0.3"};
  std::vector<std::string> closed = common;
  // Four lanes keep both workers busy, well under the in-flight limit (a
  // lane's next call can reach the server before its last has left the count).
  closed.insert(closed.end(), {"--duration-s", "2", "--concurrency", "4"});
  const ProgramRun capacity_run = runProgram(dir_, closed);
  ASSERT_EQ(capacity_run.status, 0) << capacity_run.out << capacity_run.err;
  const double capacity = loadFigure(capacity_run.out, "throughput_rps");
  const double p99_at_capacity = loadFigure(capacity_run.out, "latency_us", "p99");
  ASSERT_GT(capacity, 10.0) << capacity_run.out;

  std::vector<std::string> open = common;
  const std::string rate = std::to_string(static_cast<int>(3 * capacity));
  open.insert(open.end(), {"--duration-s", "3", "--concurrency", "256", "--rate", rate});
  const ProgramRun overload = runProgram(dir_, open);
  ASSERT_EQ(overload.status, 1) << "some calls must have been refused: " << overload.out << overload.err;
  const std::string& report = overload.out;
  std::smatch codes;
  ASSERT_TRUE(std::regex_search(report, codes, std::regex("\"error_codes\": \\{([^}]*)\\}"))) << report;
  EXPECT_TRUE(std::regex_match(std::string(codes[1]), std::regex("\"RESOURCE_EXHAUSTED\": [0-9]+")))
      << "overload may only be refused as RESOURCE_EXHAUSTED: " << report;
  const double served = loadFigure(report, "throughput_rps");
  EXPECT_GT(served, 0.6 * capacity) << "the server must go on serving at capacity: " << report;
  if (!sanitizerBuild()) {
    // Refusals take no solver time: far faster than an admitted call. The
    // admitted wait at most for the 16 in flight (four times the capacity
    // run's lanes), so their p99 stays within a small multiple of the capacity
    // run's (measured here: 5.4x on a loaded machine). Without the limit the
    // backlog of a 3 s run at 3x capacity would grow to 2 s, so the loose bound
    // still tells the two apart.
    EXPECT_LT(loadFigure(report, "error_latency_us", "p50"), loadFigure(report, "latency_us", "p50"))
        << report;
    EXPECT_LT(loadFigure(report, "latency_us", "p99"), 10.0 * p99_at_capacity + 100000.0)
        << "capacity run: " << capacity_run.out << "\noverload: " << report;
  }
}

}  // namespace
}  // namespace ccr::test

namespace ccr::test {
namespace {

TEST_F(ServerTest, AClosedLoopClientWithinTheInFlightLimitIsNeverRefused) {
  // A call's admission ends when its work is done, before the response is
  // sent, so a client that waits for each answer before its next call can
  // never be over the limit with at most that many lanes. Counted until
  // gRPC's OnDone instead, a busy machine delays the sends, and such a
  // client is refused calls it never had in flight at once.
  Ccrd ccrd(dir_, {"--max-in-flight", "8", "--workers", "2"});
  ASSERT_TRUE(ccrd.ok());
  const ProgramRun run =
      runProgram(dir_, {CCR_LOAD_BIN, "--server", ccrd.target(), "--case", dataFile("paper-supportive.json"),
                        "--duration-s", "2", "--warmup-s", "0.2", "--concurrency", "8", "--rpc", "jacobian"});
  EXPECT_EQ(run.status, 0) << run.out << run.err;
  EXPECT_EQ(loadFigure(run.out, "errors"), 0) << run.out;
}

}  // namespace
}  // namespace ccr::test
