// The DDS bridge as processes: a real ccrd --dds, the real ccr-sim-driver and
// ccr-sim-tracker, and this test as a Cyclone participant, on loopback only.
// Domains 120-139 are this file's, one per test.
#include "dds_harness.hpp"

namespace ccr::test {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

class DdsBridgeTest : public ServerTest {};

/// The bridge's warm chain replayed in-process: every shape it published
/// (in order, from the inputs it reports) solved with the library, warm from
/// the previous converged one, cold when that fails, as the bridge does.
struct Replay {
  CaseSpec spec = defaultSystemCase();
  System system = System::build(spec);
  Workspace ws{system};
  SolverState live;

  Solution next(const std::vector<Actuation>& q) {
    SolveSummary s = solve(system, q, spec.solver, ws, live.valid() ? &live : nullptr);
    if (!s.converged && live.valid()) s = solve(system, q, spec.solver, ws, nullptr);
    if (s.converged) ws.saveState(live);
    return extractSolution(system, q, spec.solver, ws, 50);
  }
};

std::vector<Actuation> actuationOf(const ShapeCopy& shape) {
  std::vector<Actuation> q;
  for (const dds::InputRecord& in : shape.inputs) q.push_back(in.q);
  return q;
}

TEST_F(DdsBridgeTest, ShapesEqualTheLibrarysSolveOfTheSameActuation) {
  const int domain = 120;
  // Samples come one by one here, not as a stream: no staleness in between.
  writeFile(dir_ / "ccrd.json", R"({"dds": {"stale_after_ms": 600000}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();

  const CaseSpec spec = defaultSystemCase();
  const System system = System::build(spec);
  std::vector<Actuation> q = system.nominalActuation();
  const int steps = 6;
  for (int k = 1; k <= steps; ++k) {
    // Moves of a few mm and a knob change: warm solves of 2-4 iterations.
    q[0].insertion_mm = 100.0 + 3.0 * k;
    q[1].insertion_mm = 40.0 - 1.0 * k;
    q[0].curvature_per_mm = 0.02 - 0.001 * k;
    peer.write("operative", q[0], static_cast<uint64_t>(k));
    peer.write("supportive", q[1], static_cast<uint64_t>(k));
    ASSERT_TRUE(peer.waitUntil(
        [&] {
          return !peer.shapes.empty() && peer.shapes.back().inputs.size() == 2 &&
                 peer.shapes.back().inputs[0].sequence == static_cast<uint64_t>(k) &&
                 peer.shapes.back().inputs[1].sequence == static_cast<uint64_t>(k);
        },
        seconds(10)))
        << "no shape for step " << k << "; ccrd:\n"
        << ccrd.log();
  }
  // Every published shape, replayed: the same numbers to 1e-9 mm.
  Replay replay;
  uint64_t expected_sequence = 1;
  for (const ShapeCopy& shape : peer.shapes) {
    EXPECT_EQ(shape.sequence, expected_sequence++);
    const Solution mine = replay.next(actuationOf(shape));
    ASSERT_EQ(mine.summary.converged, shape.converged);
    for (size_t r = 0; r < 2; ++r) {
      EXPECT_LT((mine.robots[r].tip.position_mm - shape.tips[r].position_mm).norm(), 1e-9) << "robot " << r;
      EXPECT_LT(mine.robots[r].tip.orientation.angularDistance(shape.tips[r].orientation), 1e-12);
      ASSERT_EQ(mine.robots[r].shape.size(), shape.shape[r].size());
      for (size_t k = 0; k < shape.shape[r].size(); ++k)
        EXPECT_LT((mine.robots[r].shape[k].position_mm - shape.shape[r][k]).norm(), 1e-9);
    }
  }
  // The last actuation's shape is also the library's cold solve of it, to the
  // solver's tolerance (the warm and cold solves meet at one equilibrium).
  Workspace cold_ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, cold_ws).converged);
  EXPECT_LT((tipPose(system, cold_ws, 0).position_mm - peer.shapes.back().tips[0].position_mm).norm(), 1e-3);
  EXPECT_TRUE(peer.shapes.back().warm_started);

  // dds-echo prints the same shape in the contract's result format.
  const ProgramRun echo = runProgram(dir_, {CCR_CLI, "dds-echo", "--dds-domain", std::to_string(domain),
                                            "--topic", "shape", "--count", "1", "--timeout-s", "20"});
  ASSERT_EQ(echo.status, 0) << echo.err;
  EXPECT_NE(echo.out.find("\"robots\":[{\"name\":\"operative\""), std::string::npos)
      << echo.out.substr(0, 300);
  EXPECT_NE(echo.out.find("\"sequence\":" + std::to_string(peer.shapes.back().sequence)), std::string::npos);
  EXPECT_NE(echo.out.find("\"converged\":true"), std::string::npos);
  EXPECT_EQ(std::count(echo.out.begin(), echo.out.end(), '\n'), 1);
}

TEST_F(DdsBridgeTest, BadSamplesAreRejectedCountedLoggedOnceAndChangeNothing) {
  const int domain = 121;
  // Samples come one by one here, not as a stream: no staleness in between.
  writeFile(dir_ / "ccrd.json", R"({"dds": {"stale_after_ms": 600000}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();
  const System system = System::build(defaultSystemCase());
  const std::vector<Actuation> good = system.nominalActuation();
  peer.write("operative", good[0], 1);
  peer.write("supportive", good[1], 1);
  ASSERT_TRUE(peer.waitUntil([&] { return !peer.shapes.empty(); }, seconds(10))) << ccrd.log();
  const size_t shapes_before = peer.shapes.size();

  Actuation nan = good[0], inf = good[0], limit = good[0], knob = good[0];
  nan.insertion_mm = std::nan("");
  inf.rotation_rad = INFINITY;
  limit.insertion_mm = 1500.0;  // the proximal shaft is 1000 mm
  knob.curvature_per_mm = 1.0;  // beyond pi / 77 mm
  peer.write("operative", nan, 2);
  peer.write("operative", inf, 3);
  peer.write("operative", limit, 4);
  peer.write("operative", knob, 5);
  peer.write("nobody", good[0], 6);
  ASSERT_TRUE(peer.waitUntil(
      [&] {
        return peer.lastStatus() && peer.lastStatus()->rejected == 4 && peer.lastStatus()->unknown_ids == 1;
      },
      seconds(10)))
      << ccrd.log();
  peer.collectFor(milliseconds(300));
  EXPECT_EQ(peer.shapes.size(), shapes_before) << "a shape was published from a bad sample";
  EXPECT_EQ(peer.lastStatus()->published, 1u);
  EXPECT_NE(peer.lastStatus()->last_problem.find("curvature_per_mm"), std::string::npos)
      << peer.lastStatus()->last_problem;
  // Logged once for the burst, naming the field.
  const std::string log = ccrd.log();
  size_t lines = 0;
  for (size_t at = log.find("rejected"); at != std::string::npos; at = log.find("rejected", at + 1)) ++lines;
  EXPECT_EQ(lines, 1u) << log;
  EXPECT_NE(log.find("insertion_mm: nan is not finite"), std::string::npos) << log;

  // The last good state stays: a new supportive sample solves with the good operative one.
  Actuation moved = good[1];
  moved.insertion_mm = 38.0;
  peer.write("supportive", moved, 7);
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() > shapes_before; }, seconds(10))) << ccrd.log();
  const ShapeCopy& shape = peer.shapes.back();
  EXPECT_EQ(shape.inputs[0].sequence, 1u);
  EXPECT_EQ(shape.inputs[0].q.insertion_mm, good[0].insertion_mm);
  EXPECT_EQ(shape.inputs[1].q.insertion_mm, 38.0);
  EXPECT_TRUE(shape.converged);
}

TEST_F(DdsBridgeTest, DriverGoneMeansStaleAndNoShapesUntilItIsBack) {
  const int domain = 122;
  Ccrd ccrd(dir_, bridgeArgs(domain));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  {
    Process driver(driverArgs(domain, 100, 0), dir_ / "driver1.out", dir_ / "driver1.err");
    ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 20 && peer.lastStateIs(ccr_RUNNING); },
                               seconds(20)))
        << ccrd.log();
    driver.signal(SIGKILL);  // gone without a goodbye: only the missing samples tell
    driver.wait(seconds(10));
  }
  const Clock::time_point killed = Clock::now();
  ASSERT_TRUE(peer.waitUntil([&] { return peer.lastStateIs(ccr_STALE); }, seconds(5))) << ccrd.log();
  const double stale_after_s = std::chrono::duration<double>(Clock::now() - killed).count();
  EXPECT_LT(stale_after_s, sanitizerBuild() ? 3.0 : 1.5);  // stale_after_ms 500 + a status period
  peer.collectFor(milliseconds(100));
  const uint64_t last_sequence = peer.shapes.back().sequence;
  peer.collectFor(milliseconds(1000));
  EXPECT_EQ(peer.shapes.back().sequence, last_sequence) << "shapes while STALE";
  EXPECT_TRUE(peer.lastStateIs(ccr_STALE));
  EXPECT_NE(peer.lastStatus()->last_problem.find("no sample from robot"), std::string::npos)
      << peer.lastStatus()->last_problem;

  // Back: shapes resume, no restart of ccrd.
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver2.out", dir_ / "driver2.err");
  ASSERT_TRUE(peer.waitUntil(
      [&] { return peer.shapes.back().sequence >= last_sequence + 10 && peer.lastStateIs(ccr_RUNNING); },
      seconds(20)))
      << ccrd.log();
  // A driver that stops properly (SIGTERM: its writer is deleted) is seen as
  // gone at once, through liveliness.
  driver.signal(SIGTERM);
  EXPECT_EQ(driver.wait(seconds(10)), 0);
  ASSERT_TRUE(peer.waitUntil([&] { return peer.lastStateIs(ccr_STALE); }, seconds(5)));
  EXPECT_NE(ccrd.log().find("liveliness lost"), std::string::npos) << ccrd.log();
}

TEST_F(DdsBridgeTest, CcrdRestartedUnderARunningDriverPicksTheStreamUp) {
  const int domain = 123;
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver.out", dir_ / "driver.err");
  {
    Ccrd first(dir_, bridgeArgs(domain), "ccrd1");
    ASSERT_TRUE(first.ok());
    ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 10; }, seconds(20))) << first.log();
    EXPECT_EQ(first.stop(), 0);
  }
  peer.shapes.clear();
  Ccrd second(dir_, bridgeArgs(domain), "ccrd2");
  ASSERT_TRUE(second.ok());
  // The new ccrd's own sequence starts again at 1.
  ASSERT_TRUE(peer.waitUntil(
      [&] {
        return std::count_if(peer.shapes.begin(), peer.shapes.end(),
                             [](const ShapeCopy& s) { return s.sequence < 100; }) >= 10;
      },
      seconds(20)))
      << second.log();
  EXPECT_TRUE(driver.running());
}

TEST_F(DdsBridgeTest, TrackerErrorIsThePerturbationAndDropoutsStopOnlyTheErrors) {
  const int domain = 124;
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "default",
      "sensors": [{"sensor_id": "aurora-1", "robot": "operative", "position_mm": [0, 0, 2]}]}]}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 5; }, seconds(20))) << ccrd.log();
  const double perturb_mm = 0.6, perturb_deg = 1.5, noise_mm = 0.02, noise_deg = 0.01;
  const double duration_s = sanitizerBuild() ? 6.0 : 4.0;
  const double dropout_from = 1.5, dropout_to = 2.5;
  Process tracker({CCR_SIM_TRACKER,
                   "--dds-domain",
                   std::to_string(domain),
                   "--sensor-id",
                   "aurora-1",
                   "--sensor-position-mm",
                   "0,0,2",
                   "--perturb-mm",
                   "0,0.6,0",
                   "--perturb-deg",
                   std::to_string(perturb_deg),
                   "--noise-mm",
                   std::to_string(noise_mm),
                   "--noise-deg",
                   std::to_string(noise_deg),
                   "--rate-hz",
                   "40",
                   "--duration-s",
                   std::to_string(duration_s),
                   "--dropout-s",
                   std::to_string(dropout_from) + ":" + std::to_string(dropout_to)},
                  dir_ / "tracker.out", dir_ / "tracker.err");
  // What RViz gets of it: the tracker's markers beside the shape's.
  Process markers({CCR_CLI, "dds-echo", "--dds-domain", std::to_string(domain), "--topic", "markers",
                   "--timeout-s", std::to_string(duration_s + 1.0)},
                  dir_ / "markers.jsonl", dir_ / "markers.err");
  const Clock::time_point start = Clock::now();
  ASSERT_TRUE(peer.waitUntil([&] { return !tracker.running(); }, seconds(60)));
  peer.collectFor(milliseconds(700));
  ASSERT_GE(peer.errors.size(), 40u) << ccrd.log() << readFile(dir_ / "tracker.err");
  ASSERT_TRUE(peer.waitUntil([&] { return !markers.running(); }, seconds(30)));
  {
    // Each tracker array: the measured position (a sphere), the error arrow
    // from the model's sensor position to it, the error in words; the
    // arrow's length is the error the text gives, which is the perturbation.
    std::istringstream in(readFile(dir_ / "markers.jsonl"));
    int arrays = 0;
    for (std::string line; std::getline(in, line);) {
      if (line.find(R"("ns":"default/tracker")") == std::string::npos) continue;
      ++arrays;
      const size_t text_at = line.find(R"("text":"aurora-1: )");
      ASSERT_NE(text_at, std::string::npos) << line;
      const double text_mm = std::strtod(line.c_str() + text_at + 19, nullptr);
      EXPECT_NEAR(text_mm, perturb_mm, 0.15) << line;
      const size_t arrow_at = line.find(R"("type":"ARROW")");
      ASSERT_NE(arrow_at, std::string::npos) << line;
      const size_t points_at = line.find(R"("points":[[)", arrow_at);
      ASSERT_NE(points_at, std::string::npos) << line;
      double p[6];
      const char* c = line.c_str() + points_at + 11;
      for (double& v : p) {
        char* end = nullptr;
        v = std::strtod(c, &end);
        c = end;
        while (*c == ',' || *c == '[' || *c == ']') ++c;
      }
      const double arrow_mm = 1e3 * std::sqrt((p[3] - p[0]) * (p[3] - p[0]) + (p[4] - p[1]) * (p[4] - p[1]) +
                                              (p[5] - p[2]) * (p[5] - p[2]));
      EXPECT_NEAR(arrow_mm, text_mm, 0.006) << line;
    }
    EXPECT_GE(arrays, 10) << readFile(dir_ / "markers.err");
  }
  double sum_p = 0, sum_o = 0, max_dev_p = 0;
  for (const ErrorCopy& e : peer.errors) {
    sum_p += e.position_error_mm;
    sum_o += e.orientation_error_deg;
    max_dev_p = std::max(max_dev_p, std::abs(e.position_error_mm - perturb_mm));
  }
  const double mean_p = sum_p / peer.errors.size(), mean_o = sum_o / peer.errors.size();
  // Within the noise: 0.02 mm per axis (0.035 mm 3-D), 0.01 deg per axis.
  EXPECT_NEAR(mean_p, perturb_mm, 0.02);
  EXPECT_LT(max_dev_p, 0.15);
  EXPECT_NEAR(mean_o, perturb_deg, 0.05);
  // The dropout: about 40 invisible samples, no error for them, shapes all along.
  const StatusCopy* status = peer.lastStatus();
  ASSERT_NE(status, nullptr);
  EXPECT_GE(status->tracker_dropouts, 30u);
  EXPECT_LE(status->tracker_dropouts, 50u);
  std::vector<int64_t> times;
  for (const ErrorCopy& e : peer.errors) times.push_back(e.tracker_ns);
  std::sort(times.begin(), times.end());
  int64_t longest_gap = 0;
  for (size_t k = 1; k < times.size(); ++k) longest_gap = std::max(longest_gap, times[k] - times[k - 1]);
  EXPECT_GT(longest_gap, 800'000'000) << "no gap in the errors where the tracker dropped out";
  const int64_t start_ns =
      dds::nowNs() - std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start).count();
  const int64_t gap_from = start_ns + static_cast<int64_t>(dropout_from * 1e9) + 100'000'000;
  const int64_t gap_to = start_ns + static_cast<int64_t>(dropout_to * 1e9) - 100'000'000;
  const auto shapes_in_gap = std::count_if(peer.shapes.begin(), peer.shapes.end(), [&](const ShapeCopy& s) {
    return s.actuation_ns > gap_from && s.actuation_ns < gap_to;
  });
  EXPECT_GT(shapes_in_gap, 20) << "shapes stopped during the tracker dropout";
}

TEST_F(DdsBridgeTest, AStoppedSubscriberSlowsNeitherTheSolverNorTheOthers) {
  const int domain = 125;
  Ccrd ccrd(dir_, bridgeArgs(domain));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  // A subscriber that stops dead (SIGSTOP: it neither reads nor acknowledges).
  Process frozen(
      {CCR_CLI, "dds-echo", "--dds-domain", std::to_string(domain), "--topic", "shape", "--timeout-s", "120"},
      dir_ / "frozen.out", dir_ / "frozen.err");
  Process driver(driverArgs(domain, 200, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 50; }, seconds(20))) << ccrd.log();
  ASSERT_GT(readFile(dir_ / "frozen.out").size(), 0u) << "the other subscriber never matched";
  frozen.signal(SIGSTOP);
  peer.collectFor(milliseconds(200));
  const size_t before = peer.shapes.size();
  const uint64_t published_before = peer.lastStatus()->published;
  peer.collectFor(seconds(3));
  const size_t received = peer.shapes.size() - before;
  const uint64_t published = peer.lastStatus()->published - published_before;
  // 200 Hz for 3 s: ~600 actuations, solved or superseded; a blocked writer
  // would publish next to none (half is the bar: CI runs tests two at a time).
  EXPECT_GT(published, sanitizerBuild() ? 100u : 300u);
  EXPECT_GT(static_cast<double>(received), 0.9 * static_cast<double>(published));
  std::vector<double> latency_ms;
  for (size_t k = before; k < peer.shapes.size(); ++k)
    latency_ms.push_back((peer.shapes[k].received_ns - peer.shapes[k].actuation_ns) * 1e-6);
  std::sort(latency_ms.begin(), latency_ms.end());
  ASSERT_FALSE(latency_ms.empty());
  const double p90 = latency_ms[latency_ms.size() * 9 / 10];
  EXPECT_LT(p90, sanitizerBuild() ? 100.0 : 20.0) << "driver write to shape received, p90";
  // Every accepted sample was used by a solve or superseded (a tick's samples
  // may still be pending: at most one per robot).
  const StatusCopy& last = *peer.lastStatus();
  EXPECT_LE(last.received - last.rejected - last.consumed - last.superseded, 2u);
  EXPECT_GT(last.consumed, 0u);
  frozen.signal(SIGCONT);
  frozen.signal(SIGKILL);
}

TEST_F(DdsBridgeTest, ARos2JointStateDriverDrivesTheBridgeLikeAnActuatorStateOne) {
  const int domain = 127;
  Ccrd ccrd(dir_, bridgeArgs(domain));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  std::vector<std::string> argv = driverArgs(domain, 100, 0);
  argv.push_back("--joint-state");
  argv.push_back("default");
  Process driver(argv, dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(
      peer.waitUntil([&] { return peer.shapes.size() >= 20 && peer.lastStateIs(ccr_RUNNING); }, seconds(20)))
      << ccrd.log() << readFile(dir_ / "driver.err");
  // Metres and 1/m on the wire, mm and 1/mm in the shape's inputs.
  const ShapeCopy& shape = peer.shapes.back();
  EXPECT_NEAR(shape.inputs[0].q.insertion_mm, 100.0, 5.0 + 1e-9);
  EXPECT_NEAR(shape.inputs[0].q.curvature_per_mm, 0.02, 1e-12);
  EXPECT_NEAR(shape.inputs[1].q.insertion_mm, 40.0, 2.5 + 1e-9);
  EXPECT_TRUE(shape.converged);
  EXPECT_EQ(peer.lastStatus()->rejected, 0u);
}

TEST_F(DdsBridgeTest, TrackerOverOpenIgtlinkGivesTheSameErrorAndReconnects) {
  const int domain = 126;
  // The simulated tracker as an OpenIGTLink server on 127.0.0.1 (as PlusServer is).
  const double duration_s = sanitizerBuild() ? 5.0 : 2.5;
  auto startTracker = [&](const std::string& port, const std::string& name) {
    std::vector<std::string> argv = {CCR_SIM_TRACKER,
                                     "--dds-domain",
                                     std::to_string(domain),
                                     "--sensor-id",
                                     "plus-tool",
                                     "--perturb-mm",
                                     "0.8,0,0",
                                     "--noise-mm",
                                     "0.02",
                                     "--noise-deg",
                                     "0.01",
                                     "--rate-hz",
                                     "40",
                                     "--duration-s",
                                     std::to_string(duration_s),
                                     "--igtl-listen",
                                     port,
                                     "--igtl-port-file",
                                     (dir_ / (name + ".port")).string()};
    return std::make_unique<Process>(argv, dir_ / (name + ".out"), dir_ / (name + ".err"));
  };
  auto tracker = startTracker("0", "tracker1");
  std::string port;
  const Clock::time_point until = Clock::now() + seconds(20);
  while (port.empty() && Clock::now() < until) {
    if (fs::exists(dir_ / "tracker1.port")) port = readFile(dir_ / "tracker1.port");
    std::this_thread::sleep_for(milliseconds(10));
  }
  ASSERT_FALSE(port.empty()) << readFile(dir_ / "tracker1.err");
  port.erase(port.find_last_not_of("\n") + 1);
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "default",
      "sensors": [{"sensor_id": "plus-tool", "robot": "operative"}]}]}})");
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.push_back("--igtl");
  args.push_back("127.0.0.1:" + port);
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return !tracker->running(); }, seconds(60)));
  peer.collectFor(milliseconds(300));
  ASSERT_GE(peer.errors.size(), 20u) << ccrd.log() << readFile(dir_ / "tracker1.err");
  double sum = 0;
  for (const ErrorCopy& e : peer.errors) sum += e.position_error_mm;
  EXPECT_NEAR(sum / peer.errors.size(), 0.8, 0.02);
  EXPECT_NE(ccrd.log().find("connection lost; reconnecting"), std::string::npos) << ccrd.log();

  // The server comes back on the same port: ccrd reconnects by itself.
  const size_t before = peer.errors.size();
  tracker = startTracker(port, "tracker2");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.errors.size() >= before + 20; }, seconds(30)))
      << ccrd.log() << readFile(dir_ / "tracker2.err");
}

TEST_F(DdsBridgeTest, GrpcLoadAndTheLiveStreamDoNotStallEachOther) {
  const int domain = 128;
  Ccrd ccrd(dir_, bridgeArgs(domain));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 200, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 50; }, seconds(20))) << ccrd.log();
  peer.collectFor(milliseconds(100));
  // Alone: shapes in one second.
  size_t before = peer.shapes.size();
  peer.collectFor(seconds(1));
  const size_t alone = peer.shapes.size() - before;
  // With gRPC clients solving as fast as they can (closed loop, 4 lanes) on the same ccrd.
  const std::string load_s = sanitizerBuild() ? "4" : "2";
  Process load({CCR_LOAD_BIN, "--server", ccrd.target(), "--case", dataFile("paper-supportive.json"),
                "--duration-s", load_s, "--concurrency", "4", "--warmup-s", "0.2", "--perturb-mm", "2"},
               dir_ / "load.out", dir_ / "load.err");
  peer.collectFor(milliseconds(500));
  before = peer.shapes.size();
  peer.collectFor(seconds(1));
  const size_t loaded = peer.shapes.size() - before;
  ASSERT_EQ(load.wait(seconds(120)), 0) << readFile(dir_ / "load.err");
  const std::string report = readFile(dir_ / "load.out");
  std::cout << "shapes per second: " << alone << " alone, " << loaded << " beside the gRPC load " << report;
  // gRPC answered every request while the stream ran...
  EXPECT_NE(report.find("\"errors\": 0,"), std::string::npos) << report;
  EXPECT_EQ(report.find("\"requests\": 0,"), std::string::npos) << report;
  // ...and the stream kept going beside it: the two share the cores, not a queue.
  EXPECT_GT(alone, sanitizerBuild() ? 20u : 100u);
  EXPECT_GT(static_cast<double>(loaded), 0.3 * static_cast<double>(alone))
      << "alone " << alone << ", loaded " << loaded << "; " << report;
  EXPECT_TRUE(peer.lastStateIs(ccr_RUNNING));
}

}  // namespace
}  // namespace ccr::test
