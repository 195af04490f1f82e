// ccrd --igtl-out: live shapes to an OpenIGTLink receiver (3D Slicer's
// OpenIGTLinkIF in a lab; here tests/dds/igtl/igtl_receiver.cpp, a separate
// process that reads with libopenigtlink's message classes). POLYDATA points
// are float32 in the format, so they are compared with the bridge's shape
// rounded to float32 (what any receiver can get), within 1e-6 mm.
// Domains 150-159 are this file's.
#include <cstring>

#include "ccr/case_io.hpp"
#include "dds_harness.hpp"

namespace ccr::test {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

struct IgtlLine {
  int connection = -1;
  std::string device, type;
  int64_t stamp_ns = 0;
  std::vector<Vec3> points;
  std::vector<double> diameters;
};

std::vector<double> numbers(const std::string& text) {
  std::vector<double> out;
  for (const char* c = text.c_str(); *c;) {
    if ((*c >= '0' && *c <= '9') || *c == '-' || *c == '.') {
      char* end = nullptr;
      out.push_back(std::strtod(c, &end));
      c = end;
    } else {
      ++c;
    }
  }
  return out;
}

std::string field(const std::string& line, const std::string& key, char open, char close) {
  const size_t at = line.find("\"" + key + "\":");
  if (at == std::string::npos) return {};
  size_t from = at + key.size() + 3, depth = 0, to = from;
  if (line[from] != open) {
    to = line.find_first_of(",}", from);
    return line.substr(from, to - from);
  }
  for (; to < line.size(); ++to) {
    if (line[to] == open) ++depth;
    if (line[to] == close && --depth == 0) break;
  }
  return line.substr(from, to + 1 - from);
}

std::vector<IgtlLine> readReceiver(const fs::path& path) {
  std::vector<IgtlLine> out;
  std::istringstream in(readFile(path));
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line.back() != '}') continue;  // a line being written
    IgtlLine l;
    l.connection = std::atoi(field(line, "connection", '[', ']').c_str());
    const std::string device = field(line, "device", '[', ']');
    l.device = device.size() >= 2 ? device.substr(1, device.size() - 2) : device;
    const std::string type = field(line, "type", '[', ']');
    l.type = type.size() >= 2 ? type.substr(1, type.size() - 2) : type;
    l.stamp_ns = std::atoll(field(line, "stamp_ns", '[', ']').c_str());
    const std::vector<double> p = numbers(field(line, "points", '[', ']'));
    for (size_t k = 0; k + 2 < p.size(); k += 3) l.points.emplace_back(p[k], p[k + 1], p[k + 2]);
    l.diameters = numbers(field(line, "diameter_mm", '[', ']'));
    out.push_back(std::move(l));
  }
  return out;
}

int waitForPort(const fs::path& file) {
  for (const Clock::time_point until = Clock::now() + seconds(10); Clock::now() < until;) {
    if (fs::exists(file)) return std::atoi(readFile(file).c_str());
    std::this_thread::sleep_for(milliseconds(5));
  }
  return 0;
}

/// The pair with outer diameters, registered as "pair" from a case file.
CaseSpec pairWithDiameters() {
  CaseSpec spec = defaultSystemCase();
  for (SegmentSpec& s : spec.robots[0].segments) s.outer_diameter_mm = 2.0;
  spec.robots[1].segments[0].outer_diameter_mm = 3.0;
  return spec;
}

std::string pairConfig(const fs::path& dir, const std::string& extra) {
  writeFile(dir / "pair.json", caseToJson(pairWithDiameters()));
  return R"({"dds": {"stale_after_ms": 600000, "shape_points": 20, "coalesce_us": 500000)" + extra +
         R"(, "systems": [{"system": "pair", "case_file": ")" + (dir / "pair.json").string() + R"("}]}})";
}

/// Each POLYDATA of `lines` from connection `connection` whose stamp is a
/// shape's: its points are that shape's, rounded to float32, within 1e-6 mm;
/// its diameters the segments'. Returns how many were checked.
int checkPolydata(const std::vector<IgtlLine>& lines, const std::vector<ShapeCopy>& shapes, int connection) {
  const System system = System::build(pairWithDiameters());
  int checked = 0;
  for (const IgtlLine& l : lines) {
    if (l.type != "POLYDATA" || l.connection != connection) continue;
    const ShapeCopy* shape = nullptr;
    // OpenIGTLink stamps are 32.32 fixed-point seconds: the nanoseconds come
    // back within a nanosecond or so (shapes are milliseconds apart).
    for (const ShapeCopy& s : shapes)
      if (std::llabs(s.actuation_ns - l.stamp_ns) <= 1000) shape = &s;
    if (shape == nullptr) continue;
    const int r = l.device == "pair/operative" ? 0 : l.device == "pair/supportive" ? 1 : -1;
    EXPECT_GE(r, 0) << l.device;
    if (r < 0) continue;
    EXPECT_EQ(l.points.size(), shape->shape[r].size()) << l.device;
    EXPECT_EQ(l.diameters.size(), l.points.size()) << l.device;
    for (size_t k = 0; k < l.points.size() && k < shape->shape[r].size(); ++k)
      for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(l.points[k][i], static_cast<double>(static_cast<float>(shape->shape[r][k][i])), 1e-6)
            << l.device << " point " << k;
    // Operative: 2 mm everywhere; supportive: 3 mm on its first segment
    // (the base's sample), the markers' default where the case gives none (the tip's).
    if (!l.diameters.empty()) {
      EXPECT_EQ(l.diameters.front(), r == 0 ? 2.0 : 3.0) << l.device;
      EXPECT_NEAR(l.diameters.back(), r == 0 ? 2.0 : 1.5, 1e-6) << l.device;
    }
    ++checked;
  }
  (void)system;
  return checked;
}

class IgtlOutTest : public ServerTest {};

TEST_F(IgtlOutTest, PolydataPointsAreTheShapeThroughAReconnect) {
  const int domain = 150;
  Process receiver({CCR_IGTL_RECEIVER, "--port-file", (dir_ / "port").string(), "--out",
                    (dir_ / "received.jsonl").string(), "--close-after", "4"},
                   dir_ / "receiver.out", dir_ / "receiver.err");
  const int port = waitForPort(dir_ / "port");
  ASSERT_GT(port, 0) << readFile(dir_ / "receiver.err");
  writeFile(dir_ / "ccrd.json", pairConfig(dir_, ""));
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.insert(args.end(), {"--igtl-out", "127.0.0.1:" + std::to_string(port)});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();

  const System system = System::build(pairWithDiameters());
  std::vector<Actuation> q = system.nominalActuation();
  uint64_t sequence = 0;
  auto move = [&](double step_mm) {
    q[0].insertion_mm += step_mm;
    q[0].rotation_rad += 0.05;
    ++sequence;
    peer.write("operative", q[0], sequence);
    peer.write("supportive", q[1], sequence);
  };
  // Shapes until the receiver has closed its first connection (after 4
  // POLYDATA) and ccrd has sent on a second one.
  bool reconnected = false;
  for (int k = 0; k < 400 && !reconnected; ++k) {
    move(k % 2 ? 0.5 : -0.5);
    const size_t before = peer.shapes.size();
    peer.waitUntil([&] { return peer.shapes.size() > before; }, seconds(10));
    std::this_thread::sleep_for(milliseconds(40));  // one shape per rate-capped send (30 Hz)
    for (const IgtlLine& l : readReceiver(dir_ / "received.jsonl"))
      reconnected = reconnected || l.connection == 1;
  }
  ASSERT_TRUE(reconnected) << "no second connection; ccrd:\n" << ccrd.log();
  peer.collectFor(milliseconds(300));
  const std::vector<IgtlLine> lines = readReceiver(dir_ / "received.jsonl");
  EXPECT_GE(checkPolydata(lines, peer.shapes, 0), 2);
  EXPECT_GE(checkPolydata(lines, peer.shapes, 1), 1);
  // The tips come as TRANSFORMs named as the polylines.
  bool tip = false;
  for (const IgtlLine& l : lines) tip = tip || (l.type == "TRANSFORM" && l.device == "pair/operative");
  EXPECT_TRUE(tip);
  EXPECT_NE(ccrd.log().find("OpenIGTLink out 127.0.0.1:" + std::to_string(port) + ": connected"),
            std::string::npos);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

double quantile(std::vector<double> v, double p) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * v.size()))];
}

TEST_F(IgtlOutTest, AReceiverThatStopsReadingSlowsNeitherDdsNorGrpc) {
  const int domain = 151;
  // Reads 60 POLYDATA (a second at 30 Hz, 2 robots), then reads nothing.
  Process receiver({CCR_IGTL_RECEIVER, "--port-file", (dir_ / "port").string(), "--out",
                    (dir_ / "received.jsonl").string(), "--stall-after", "60"},
                   dir_ / "receiver.out", dir_ / "receiver.err");
  const int port = waitForPort(dir_ / "port");
  ASSERT_GT(port, 0) << readFile(dir_ / "receiver.err");
  std::vector<std::string> args = bridgeArgs(domain);
  args.insert(args.end(), {"--igtl-out", "127.0.0.1:" + std::to_string(port)});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 200, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 50; }, seconds(20))) << ccrd.log();

  std::mutex grpc_mutex;
  std::vector<std::pair<Clock::time_point, double>> grpc_ms;
  std::atomic<bool> grpc_stop{false};
  std::atomic<int> grpc_errors{0};
  std::thread grpc_client([&] {
    Client client(ccrd.clientOptions());
    v1::Case request;
    request.set_system_id("default");
    while (!grpc_stop) {
      v1::SolveResult result;
      const Clock::time_point start = Clock::now();
      if (!client.solve(request, &result).ok()) ++grpc_errors;
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      std::lock_guard<std::mutex> lock(grpc_mutex);
      grpc_ms.emplace_back(start, ms);
      std::this_thread::sleep_for(milliseconds(2));
    }
  });
  struct Phase {
    double shapes_per_s = 0, bridge_ms = 0, grpc_ms = 0;
  };
  auto measure = [&](milliseconds span) {
    Phase phase;
    const size_t first = peer.shapes.size();
    const Clock::time_point from = Clock::now();
    peer.collectFor(span);
    const Clock::time_point to = Clock::now();
    phase.shapes_per_s = (peer.shapes.size() - first) / std::chrono::duration<double>(to - from).count();
    std::vector<double> latency;
    for (size_t k = first; k < peer.shapes.size(); ++k)
      latency.push_back((peer.shapes[k].received_ns - peer.shapes[k].actuation_ns) * 1e-6);
    phase.bridge_ms = quantile(latency, 0.5);
    std::vector<double> calls;
    {
      std::lock_guard<std::mutex> lock(grpc_mutex);
      for (const auto& [at, ms] : grpc_ms)
        if (at >= from && at < to) calls.push_back(ms);
    }
    phase.grpc_ms = quantile(calls, 0.5);
    return phase;
  };
  // While the receiver reads.
  const Phase reading = measure(milliseconds(1000));
  // Until it has stopped reading, then with it stalled (its 4 kB buffer and
  // the kernel's send buffer full; ccrd drops the connection after 1 s
  // without progress and connects again).
  ASSERT_TRUE(
      peer.waitUntil([&] { return readReceiver(dir_ / "received.jsonl").size() >= 60; }, seconds(20)));
  const Phase stalled = measure(milliseconds(4000));
  grpc_stop = true;
  grpc_client.join();
  std::cout << "receiver reading: " << reading.shapes_per_s << " shapes/s, driver-to-subscriber p50 "
            << reading.bridge_ms << " ms, gRPC Solve p50 " << reading.grpc_ms << " ms\n"
            << "receiver stalled: " << stalled.shapes_per_s << " shapes/s, driver-to-subscriber p50 "
            << stalled.bridge_ms << " ms, gRPC Solve p50 " << stalled.grpc_ms << " ms\n";
  const double slack = sanitizerBuild() ? 4.0 : 1.0;
  EXPECT_GT(stalled.shapes_per_s, 0.8 / slack * reading.shapes_per_s);
  EXPECT_LT(stalled.bridge_ms, 2.0 * reading.bridge_ms + 2.0 * slack);
  EXPECT_LT(stalled.grpc_ms, 2.0 * reading.grpc_ms + 2.0 * slack);
  EXPECT_EQ(grpc_errors.load(), 0);
  EXPECT_NE(ccrd.log().find("read nothing for 1000 ms; reconnecting"), std::string::npos) << ccrd.log();
  EXPECT_TRUE(peer.lastStateIs(ccr_RUNNING));
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(IgtlOutTest, BadIgtlOutAddressesAndLongDeviceNamesAreRefusedNamingThem) {
  // Exit 2 with the reason, before anything is served.
  auto refused = [&](std::vector<std::string> args, const std::string& reason) {
    args.insert(args.begin(), {CCRD_BIN, "--listen", "127.0.0.1:0", "--metrics-listen", ""});
    const ProgramRun run = runProgram(dir_, args);
    EXPECT_EQ(run.status, 2) << run.err;
    EXPECT_NE(run.err.find(reason), std::string::npos) << run.err;
  };
  for (const char* bad : {"localhost", "host:0", "host:70000", ":18944", "host:18x"})
    refused({"--dds", "--dds-domain", "152", "--igtl-out", bad},
            std::string("--igtl-out: \"") + bad + "\" is not HOST:PORT with a port in 1..65535");
  refused({"--igtl-out", "127.0.0.1:18944"}, "--igtl-out: needs --dds");
  refused({"--dds", "--dds-domain", "152", "--igtl-out", "127.0.0.1:18944", "--igtl-out-rate-hz", "0"},
          "dds.igtl_out_rate_hz: 0");
  writeFile(dir_ / "stations.json", R"({"dds": {"tf_stations": 300}})");
  refused({"--dds", "--dds-domain", "152", "--config", (dir_ / "stations.json").string()},
          "dds.tf_stations: 300 is not in 0..256");
  // "default/supportive" fits the 20 characters; a longer system id does not.
  std::string config = pairConfig(dir_, "");
  config.replace(config.find("\"pair\""), 6, "\"operating_room\"");
  writeFile(dir_ / "long.json", config);
  refused({"--dds", "--dds-domain", "152", "--config", (dir_ / "long.json").string(), "--igtl-out",
           "127.0.0.1:18944"},
          "--igtl-out: OpenIGTLink device name \"operating_room/operative\" is 24 characters");
}

}  // namespace
}  // namespace ccr::test
