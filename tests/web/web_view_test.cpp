// ccrd's web view (docs/live.md) as processes: a real ccrd --http on 127.0.0.1
// (with --dds on the loopback-pinned Cyclone of the DDS tests where the live
// stream is needed, the real ccr-sim-driver streaming), and this test as the
// page: plain HTTP and WebSocket clients of Boost.Beast, a raw socket that
// stops reading, ccr::Client for gRPC and a BridgePeer for DDS. The browser
// itself is tests/web/browser_test.js.
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include <poll.h>

#include <atomic>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <map>
#include <mutex>
#include <thread>

#include "ccr_client.hpp"
#include "dds/dds_harness.hpp"

namespace ccr::test {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
namespace pb = google::protobuf;
using tcp = net::ip::tcp;
using std::chrono::milliseconds;
using std::chrono::seconds;

class WebViewTest : public ServerTest {};

pb::Value parseJson(const std::string& text) {
  pb::Value v;
  const auto status = pb::util::JsonStringToMessage(text, &v);
  EXPECT_TRUE(status.ok()) << status.message() << " in " << text.substr(0, 300);
  return v;
}
const pb::Value& field(const pb::Value& v, const std::string& name) {
  static const pb::Value kNull;
  const auto& fields = v.struct_value().fields();
  const auto it = fields.find(name);
  return it == fields.end() ? kNull : it->second;
}
std::string str(const pb::Value& v, const std::string& name) { return field(v, name).string_value(); }
double num(const pb::Value& v, const std::string& name) { return field(v, name).number_value(); }
Vec3 vec3(const pb::Value& list) {
  const auto& l = list.list_value();
  EXPECT_EQ(l.values_size(), 3);
  if (l.values_size() != 3) return Vec3::Zero();
  return Vec3(l.values(0).number_value(), l.values(1).number_value(), l.values(2).number_value());
}

/// The HTTP port from ccrd's ready file ("<grpc> <metrics> <http>").
int httpPort(const fs::path& dir, const std::string& name = "ccrd") {
  std::istringstream ports(readFile(dir / (name + ".ready")));
  int grpc = 0, metrics = 0, web = 0;
  ports >> grpc >> metrics >> web;
  return web;
}

struct HttpAnswer {
  int status = 0;
  std::string content_type, body;
};
HttpAnswer httpRequest(int port, http::verb verb, const std::string& target,
                       const std::map<std::string, std::string>& headers = {}) {
  net::io_context ioc;
  tcp::socket socket(ioc);
  socket.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
  http::request<http::string_body> request(verb, target, 11);
  request.set(http::field::host, "127.0.0.1:" + std::to_string(port));
  for (const auto& [k, v] : headers) request.set(k, v);
  http::write(socket, request);
  beast::flat_buffer buffer;
  http::response_parser<http::string_body> parser;
  parser.body_limit(16 << 20);
  if (verb == http::verb::head) parser.skip(true);
  http::read(socket, buffer, parser);
  HttpAnswer answer;
  answer.status = static_cast<int>(parser.get().result_int());
  answer.content_type = std::string(parser.get()[http::field::content_type]);
  answer.body = parser.get().body();
  return answer;
}

/// A page's WebSocket (synchronous; each read blocks until a message).
class Page {
 public:
  explicit Page(int port) : ws_(ioc_) {
    ws_.next_layer().connect(
        tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
    ws_.handshake("127.0.0.1:" + std::to_string(port), "/ws");
    hello = parseJson(read());
    EXPECT_EQ(str(hello, "type"), "hello");
  }
  std::string read() {
    beast::flat_buffer buffer;
    ws_.read(buffer);
    return beast::buffers_to_string(buffer.data());
  }
  /// The next message of this type (live frames in between are skipped).
  pb::Value next(const std::string& type) {
    while (true) {
      pb::Value v = parseJson(read());
      if (str(v, "type") == type) return v;
    }
  }
  /// The next answer to a request: a solution, superseded or error message.
  pb::Value answer() {
    while (true) {
      pb::Value v = parseJson(read());
      if (str(v, "type") != "live") return v;
    }
  }
  void send(const std::string& text) {
    ws_.text(true);
    ws_.write(net::buffer(text));
  }
  void sendBinary(const std::string& bytes) {
    ws_.binary(true);
    ws_.write(net::buffer(bytes));
  }
  pb::Value hello;

 private:
  net::io_context ioc_;
  websocket::stream<tcp::socket> ws_;
};

std::string solveText(int id, const std::vector<Actuation>& q) {
  std::ostringstream out;
  out.precision(17);
  out << "{\"type\":\"solve\",\"id\":" << id << ",\"system\":\"default\",\"actuation\":[";
  for (size_t r = 0; r < q.size(); ++r)
    out << (r ? "," : "") << "{\"insertion_mm\":" << q[r].insertion_mm
        << ",\"rotation_rad\":" << q[r].rotation_rad << ",\"curvature_per_mm\":" << q[r].curvature_per_mm
        << "}";
  out << "]}";
  return out.str();
}

std::vector<Vec3> tipsOf(const pb::Value& result) {
  std::vector<Vec3> tips;
  for (const pb::Value& r : field(result, "robots").list_value().values())
    tips.push_back(vec3(field(field(r, "tip"), "position_mm")));
  return tips;
}

/// An actuation of the default system away from its nominal one, inside its limits.
std::vector<Actuation> sliderActuation() {
  std::vector<Actuation> q = System::build(defaultSystemCase()).nominalActuation();
  q[0].insertion_mm += 17.25;
  q[0].rotation_rad = 0.35;
  q[0].curvature_per_mm = 0.013;
  q[1].insertion_mm += 6.5;
  q[1].rotation_rad = -0.2;
  return q;
}

/// `ccr solve` of the default system at q: the robots' tips.
std::vector<Vec3> ccrSolveTips(const fs::path& dir, const std::vector<Actuation>& q) {
  CaseSpec spec = defaultSystemCase();
  for (size_t r = 0; r < q.size(); ++r) spec.robots[r].actuation = q[r];
  writeFile(dir / "slider-case.json", caseToJson(spec));
  const ProgramRun run = runProgram(dir, {CCR_CLI, "solve", (dir / "slider-case.json").string()});
  EXPECT_EQ(run.status, 0) << run.err;
  return tipsOf(parseJson(run.out));
}

TEST_F(WebViewTest, ServesThePageAndItsAssetsFromTheBinaryAndRefusesTheRest) {
  Ccrd ccrd(dir_, {"--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  const int port = httpPort(dir_);
  ASSERT_GT(port, 0) << ccrd.log();
  EXPECT_NE(ccrd.log().find("web view on http://127.0.0.1:" + std::to_string(port) + "/"), std::string::npos)
      << ccrd.log();

  const HttpAnswer page = httpRequest(port, http::verb::get, "/");
  EXPECT_EQ(page.status, 200);
  EXPECT_EQ(page.content_type, "text/html; charset=utf-8");
  EXPECT_EQ(page.body, readFile(fs::path(CCR_SOURCE_DIR) / "client/web/index.html"));
  // three.js exactly as package-lock.json pinned it, from the binary.
  const HttpAnswer three = httpRequest(port, http::verb::get, "/vendor/three.module.js");
  EXPECT_EQ(three.status, 200);
  EXPECT_EQ(three.content_type, "text/javascript; charset=utf-8");
  EXPECT_EQ(three.body,
            readFile(fs::path(CCR_SOURCE_DIR) / "client/web/node_modules/three/build/three.module.js"));
  EXPECT_EQ(httpRequest(port, http::verb::get, "/ccr-view.js?v=1").status, 200);
  EXPECT_EQ(httpRequest(port, http::verb::get, "/vendor/addons/controls/OrbitControls.js").status, 200);
  EXPECT_EQ(httpRequest(port, http::verb::head, "/index.html").status, 200);

  const HttpAnswer missing = httpRequest(port, http::verb::get, "/../etc/passwd");
  EXPECT_EQ(missing.status, 404);
  EXPECT_NE(missing.body.find("no such file"), std::string::npos);
  EXPECT_EQ(httpRequest(port, http::verb::post, "/index.html").status, 405);
  const HttpAnswer plain_ws = httpRequest(port, http::verb::get, "/ws");
  EXPECT_EQ(plain_ws.status, 400);
  // Another site's page may not open the WebSocket.
  const HttpAnswer foreign = httpRequest(port, http::verb::get, "/ws",
                                         {{"Upgrade", "websocket"},
                                          {"Connection", "Upgrade"},
                                          {"Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="},
                                          {"Sec-WebSocket-Version", "13"},
                                          {"Origin", "http://evil.example"}});
  EXPECT_EQ(foreign.status, 403) << foreign.body;

  // Without --dds the page is told there is no live stream; the systems are there.
  Page view(port);
  EXPECT_FALSE(field(view.hello, "live").bool_value());
  ASSERT_EQ(field(view.hello, "systems").list_value().values_size(), 1);
  const pb::Value& system = field(view.hello, "systems").list_value().values(0);
  EXPECT_EQ(str(system, "id"), "default");
  EXPECT_EQ(field(system, "robots").list_value().values_size(), 2);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(WebViewTest, TheHelloCarriesTheSegmentsOuterDiametersWhereTheCaseGivesThem) {
  // The browser draws each segment a tube of its outer_diameter_mm (its
  // display radius where there is none): the hello is where it learns them.
  CaseSpec spec = defaultSystemCase();
  spec.robots[0].segments[0].outer_diameter_mm = 2.25;
  writeFile(dir_ / "diameters.json", caseToJson(spec));
  Ccrd ccrd(dir_, {"--http", "127.0.0.1:0", "--default-system", (dir_ / "diameters.json").string()});
  ASSERT_TRUE(ccrd.ok());
  const int port = httpPort(dir_);
  ASSERT_GT(port, 0) << ccrd.log();
  Page view(port);
  const pb::Value& system = field(view.hello, "systems").list_value().values(0);
  const pb::Value& robot = field(system, "robots").list_value().values(0);
  const auto& segments = field(robot, "segments").list_value().values();
  ASSERT_GE(segments.size(), 2);
  EXPECT_EQ(field(segments[0], "outer_diameter_mm").number_value(), 2.25);
  EXPECT_EQ(segments[1].struct_value().fields().count("outer_diameter_mm"), 0u) << "none given: none sent";
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(WebViewTest, ABadHttpAddressIsAClearErrorAtStart) {
  for (const auto& [address, expected] :
       std::vector<std::pair<std::string, std::string>>{{"127.0.0.1:99999", "has no port number"},
                                                        {"localhost:8080", "is not a numeric IP address"},
                                                        {"127.0.0.1:", "has no port number"},
                                                        {"300.1.1.1:80", "is not a numeric IP address"}}) {
    const ProgramRun run =
        runProgram(dir_, {CCRD_BIN, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--http", address});
    EXPECT_EQ(run.status, 2) << address << ": " << run.err;
    EXPECT_NE(run.err.find("--http: \"" + address + "\" " + expected), std::string::npos) << run.err;
  }
  const ProgramRun missing = runProgram(dir_, {CCRD_BIN, "--listen", "127.0.0.1:0", "--http"});
  EXPECT_EQ(missing.status, 2);
  EXPECT_NE(missing.err.find("--http: needs an address"), std::string::npos) << missing.err;
  // PORT alone is loopback.
  {
    Ccrd ccrd(dir_, {"--http", "0"});
    ASSERT_TRUE(ccrd.ok());
    EXPECT_NE(ccrd.log().find("web view on http://127.0.0.1:" + std::to_string(httpPort(dir_)) + "/"),
              std::string::npos)
        << ccrd.log();
    EXPECT_EQ(ccrd.stop(), 0);
  }
  const ProgramRun help = runProgram(dir_, {CCRD_BIN, "--help"});
  EXPECT_NE(help.out.find("--http [IP:]PORT"), std::string::npos);
}

TEST_F(WebViewTest, BadMessagesGetAnErrorNamingTheFieldAndChangeNothing) {
  Ccrd ccrd(dir_, {"--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  Page page(httpPort(dir_));
  const std::vector<Actuation> q = sliderActuation();
  page.send(solveText(1, q));
  const pb::Value first = page.answer();
  ASSERT_EQ(str(first, "type"), "solution") << str(first, "message");
  const std::vector<Vec3> tips = tipsOf(field(first, "result"));

  struct Bad {
    std::string text, field, says;
  };
  const std::string robot1 = R"({"insertion_mm":40,"rotation_rad":0,"curvature_per_mm":-0.02})";
  const std::vector<Bad> bad = {
      {"this is not JSON", "", "not valid JSON"},
      {"[1, 2]", "", "must be a JSON object, not an array"},
      {R"({"id": 3})", "type", "is missing"},
      {R"({"type": "jump", "id": 4})", "type", "\"jump\" is not a message type"},
      {R"({"type": "solve", "id": 5})", "actuation", "is missing"},
      {R"({"type": "solve", "id": 6, "actuation": {}})", "actuation", "must be an array, not an object"},
      {R"({"type": "solve", "id": 7, "actuation": [{"insertion_mm": "100", "rotation_rad": 0, "curvature_per_mm": 0}, )" +
           robot1 + "]}",
       "actuation[0].insertion_mm", "must be a number, not a string"},
      {R"({"type": "solve", "id": 8, "actuation": [{"insertion_mm": 100, "rotation_rad": 0}, )" + robot1 +
           "]}",
       "actuation[0].curvature_per_mm", "is missing"},
      {R"({"type": "solve", "id": 9, "actuation": [{"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0, "speed": 1}, )" +
           robot1 + "]}",
       "actuation[0].speed", "unknown field"},
      {R"({"type": "solve", "id": 10, "actuation": [)" + robot1 + "]}", "actuation",
       "has 1 entries; system \"default\" has 2 robots"},
      {R"({"type": "solve", "id": 11, "actuation": [{"insertion_mm": 5000, "rotation_rad": 0, "curvature_per_mm": 0}, )" +
           robot1 + "]}",
       "actuation[0].insertion_mm", "5000"},
      {R"({"type": "solve", "id": 12, "actuation": [{"insertion_mm": -1, "rotation_rad": 0, "curvature_per_mm": 0}, )" +
           robot1 + "]}",
       "actuation[0].insertion_mm", "-1"},
      {R"({"type": "solve", "id": 13, "system": "nope", "actuation": [)" + robot1 + "]}", "system",
       "no system \"nope\""},
      {R"({"type": "solve", "id": 14, "system": 7, "actuation": [)" + robot1 + "]}", "system",
       "not a number"},
      {R"({"type": "solve", "id": -1, "actuation": [)" + robot1 + "]}", "id", "is not an integer"},
      {R"({"type": "solve", "id": 1.5, "actuation": [)" + robot1 + "]}", "id", "is not an integer"},
      {R"({"type": "solve", "id": 15, "shape_points": 1, "actuation": [)" + robot1 + "]}", "shape_points",
       "not an integer in 2..2000"},
      {R"({"type": "solve", "id": 16, "colour": "red", "actuation": [)" + robot1 + "]}", "colour",
       "unknown field"},
  };
  for (const Bad& b : bad) {
    page.send(b.text);
    const pb::Value answer = page.answer();
    ASSERT_EQ(str(answer, "type"), "error") << b.text;
    EXPECT_EQ(str(answer, "field"), b.field) << b.text << " -> " << str(answer, "message");
    EXPECT_NE(str(answer, "message").find(b.says), std::string::npos)
        << b.text << " -> " << str(answer, "message");
    EXPECT_EQ(str(answer, "message").find('\n'), std::string::npos);
  }
  // The id is echoed when the message had a readable one.
  page.send(R"({"type": "jump", "id": 41})");
  EXPECT_EQ(num(page.answer(), "id"), 41);
  page.sendBinary(std::string("\x01\x02\x03", 3));
  const pb::Value binary = page.answer();
  EXPECT_EQ(str(binary, "type"), "error");
  EXPECT_NE(str(binary, "message").find("binary messages"), std::string::npos);

  // Nothing changed: the connection is still up and the same solve gives the same answer.
  page.send(solveText(2, q));
  const pb::Value again = page.answer();
  ASSERT_EQ(str(again, "type"), "solution") << str(again, "message");
  EXPECT_EQ(num(again, "id"), 2);
  const std::vector<Vec3> tips_again = tipsOf(field(again, "result"));
  ASSERT_EQ(tips_again.size(), tips.size());
  for (size_t r = 0; r < tips.size(); ++r) EXPECT_LT((tips_again[r] - tips[r]).norm(), 1e-9);
  // A message over the 64 KiB limit closes that page (WebSocket 1009), not ccrd or the others.
  Page big(httpPort(dir_));
  big.send(std::string(70000, ' '));
  EXPECT_THROW(big.answer(), boost::system::system_error);
  page.send(solveText(3, q));
  EXPECT_EQ(str(page.answer(), "type"), "solution");
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(WebViewTest, ASliderSolveIsTheAnswerOfCcrSolve) {
  Ccrd ccrd(dir_, {"--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  Page page(httpPort(dir_));
  const std::vector<Actuation> q = sliderActuation();
  // Twice: the second may start from the cache's cold answer of the first,
  // and must not move (the engine's cold-equivalent mode).
  for (int id = 1; id <= 2; ++id) {
    page.send(solveText(id, q));
    const pb::Value answer = page.answer();
    ASSERT_EQ(str(answer, "type"), "solution") << str(answer, "message");
    EXPECT_TRUE(field(field(answer, "result"), "converged").bool_value());
    const std::vector<Vec3> tips = tipsOf(field(answer, "result"));
    const std::vector<Vec3> expected = ccrSolveTips(dir_, q);
    ASSERT_EQ(tips.size(), expected.size());
    for (size_t r = 0; r < tips.size(); ++r)
      EXPECT_LT((tips[r] - expected[r]).norm(), 1e-6) << "robot " << r << ", solve " << id;
  }
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(WebViewTest, AFastSliderGetsItsNewestMoveSolvedAndEveryMoveAnswered) {
  Ccrd ccrd(dir_, {"--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  Page page(httpPort(dir_));
  std::vector<Actuation> q = sliderActuation();
  // Ten moves at once: the first is solved, each later one waits and is
  // superseded by the next, the last is solved. Every id gets one answer.
  for (int id = 1; id <= 10; ++id) {
    q[0].insertion_mm = 110.0 + id;
    page.send(solveText(id, q));
  }
  std::map<int, std::string> answers;
  pb::Value last;
  while (answers.size() < 10) {
    const pb::Value a = page.answer();
    const int id = static_cast<int>(num(a, "id"));
    EXPECT_EQ(answers.count(id), 0u) << "two answers for " << id;
    answers[id] = str(a, "type");
    if (str(a, "type") == "solution") last = a;
  }
  EXPECT_EQ(answers[1], "solution");
  EXPECT_EQ(answers[10], "solution");
  for (const auto& [id, type] : answers)
    EXPECT_TRUE(type == "solution" || type == "superseded") << id << type;
  EXPECT_EQ(num(last, "id"), 10);
  std::cout << std::count_if(answers.begin(), answers.end(), [](const auto& a) {
    return a.second == "superseded";
  }) << " of 10 moves superseded\n";
  q[0].insertion_mm = 120.0;
  const std::vector<Vec3> expected = ccrSolveTips(dir_, q);
  const std::vector<Vec3> tips = tipsOf(field(last, "result"));
  ASSERT_EQ(tips.size(), expected.size());
  for (size_t r = 0; r < tips.size(); ++r) EXPECT_LT((tips[r] - expected[r]).norm(), 1e-6);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

/// Reads a page's live frames on a thread of its own: (arrival, shape sequence, operative tip).
class LiveReader {
 public:
  explicit LiveReader(int port) : page_(port) {
    thread_ = std::thread([this] {
      try {
        while (!stop_) {
          pb::Value frame = parseJson(page_.read());
          if (str(frame, "type") != "live") continue;
          const auto& systems = field(frame, "systems").list_value();
          if (systems.values_size() == 0) continue;
          const pb::Value& shape = field(systems.values(0), "shape");
          Entry e{Clock::now(), 0, Vec3::Zero()};
          if (shape.has_struct_value()) {
            e.sequence = static_cast<uint64_t>(num(shape, "sequence"));
            e.tip = vec3(field(field(field(shape, "robots").list_value().values(0), "tip"), "position_mm"));
          }
          std::lock_guard<std::mutex> lock(mutex_);
          entries_.push_back(e);
        }
      } catch (const std::exception&) {
      }
    });
  }
  ~LiveReader() {
    stop_ = true;
    thread_.detach();  // blocked in a read; the process ends soon after
  }
  struct Entry {
    Clock::time_point at;
    uint64_t sequence;
    Vec3 tip;
  };
  std::vector<Entry> entries() {
    std::lock_guard<std::mutex> lock(mutex_);
    return entries_;
  }
  /// Frames that arrived in [from, to).
  size_t between(Clock::time_point from, Clock::time_point to) {
    size_t n = 0;
    for (const Entry& e : entries())
      if (e.at >= from && e.at < to) ++n;
    return n;
  }

 private:
  Page page_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<Entry> entries_;
  std::thread thread_;
};

TEST_F(WebViewTest, LiveFramesCarryThePublishedShapesAtTheViewRate) {
  const int domain = 171;
  Ccrd ccrd(dir_, {"--dds", "--dds-domain", std::to_string(domain), "--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  LiveReader reader(httpPort(dir_));
  Process driver(driverArgs(domain, 200, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 50; }, seconds(20))) << ccrd.log();
  const Clock::time_point from = Clock::now();
  peer.collectFor(seconds(2));
  const Clock::time_point to = Clock::now();
  const double rate = reader.between(from, to) / std::chrono::duration<double>(to - from).count();
  std::cout << "live frames: " << rate << " Hz beside " << peer.shapes.size() << " DDS shapes\n";
  EXPECT_GE(rate, sanitizerBuild() ? 10.0 : 24.0);
  EXPECT_LE(rate, 60.0);
  // Every frame's shape is one the bridge published, number for number.
  std::map<uint64_t, Vec3> published;
  for (const ShapeCopy& s : peer.shapes) published[s.sequence] = s.tips[0].position_mm;
  size_t checked = 0;
  uint64_t last = 0;
  for (const LiveReader::Entry& e : reader.entries()) {
    if (e.sequence == 0) continue;
    EXPECT_GE(e.sequence, last) << "frames go back in time";
    last = e.sequence;
    const auto it = published.find(e.sequence);
    if (it == published.end()) continue;  // published before the peer matched
    EXPECT_EQ(e.tip, it->second) << "frame of shape " << e.sequence;
    ++checked;
  }
  EXPECT_GT(checked, 30u);
  // Newest wins: the last frame is about the newest shape (the driver makes
  // one every 5 ms; a frame is at most a tick, 33 ms, behind).
  EXPECT_GT(last + (sanitizerBuild() ? 200 : 40), peer.shapes.back().sequence);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

TEST_F(WebViewTest, LiveFramesPlaceObjectsAtTheirSolvedPose) {
  // Two robots holding a probe (a co-manipulation case): the frame carries the
  // probe's pose from the bridge's solution, the pose ccr's library solves at
  // the frame's actuation (not a point between the robots' tips).
  const int domain = 173;
  const std::string comanip = dataFile("public-comanip.json");
  Ccrd ccrd(dir_, {"--default-system", comanip, "--dds", "--dds-domain", std::to_string(domain), "--http",
                   "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  Page page(httpPort(dir_));
  std::vector<std::string> args = driverArgs(domain, 50, 0);
  args.insert(args.end(), {"--case", comanip});
  Process driver(args, dir_ / "driver.out", dir_ / "driver.err");
  const CaseSpec spec = loadCaseFile(comanip);
  const System system = System::build(spec);
  Workspace ws(system);
  int checked = 0;
  for (const Clock::time_point until = Clock::now() + seconds(static_cast<int>(20 * slowdown()));
       checked < 5 && Clock::now() < until;) {
    const pb::Value frame = parseJson(page.read());
    if (str(frame, "type") != "live" || field(frame, "systems").list_value().values_size() == 0) continue;
    const pb::Value& shape = field(field(frame, "systems").list_value().values(0), "shape");
    if (!shape.has_struct_value() || !field(shape, "converged").bool_value()) continue;
    const auto& robots = field(shape, "robots").list_value();
    const auto& objects = field(shape, "objects").list_value();
    ASSERT_EQ(objects.values_size(), 1);
    EXPECT_EQ(str(objects.values(0), "name"), "probe");
    std::vector<Actuation> q;
    for (const pb::Value& r : robots.values()) {
      const pb::Value& input = field(r, "input");
      q.push_back({num(input, "insertion_mm"), num(input, "rotation_rad"), num(input, "curvature_per_mm")});
    }
    ASSERT_EQ(q.size(), spec.robots.size());
    ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
    const Solution library = extractSolution(system, q, spec.solver, ws, 2);
    const pb::Value& pose = field(objects.values(0), "pose");
    const Vec3 position = vec3(field(pose, "position_mm"));
    const auto& wxyz = field(pose, "orientation_wxyz").list_value();
    const Quat orientation(wxyz.values(0).number_value(), wxyz.values(1).number_value(),
                           wxyz.values(2).number_value(), wxyz.values(3).number_value());
    EXPECT_LT((position - library.objects[0].pose.position_mm).norm(), 1e-4)
        << "frame " << num(shape, "sequence");
    EXPECT_LT(orientation.angularDistance(library.objects[0].pose.orientation), 1e-6);
    ++checked;
  }
  EXPECT_EQ(checked, 5) << ccrd.log();
  driver.signal(SIGTERM);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

double quantile(std::vector<double> v, double p) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * v.size()))];
}
double median(const std::vector<double>& v) { return quantile(v, 0.5); }

/// The newest model error of a live frame's first system, and the versions it carries.
struct FrameError {
  bool present = false;
  int64_t system_version = 0, error_version = 0, shape_version = 0;
  double position_error_mm = 0;
  uint64_t count = 0;
};
FrameError frameError(const pb::Value& frame) {
  FrameError out;
  if (str(frame, "type") != "live" || field(frame, "systems").list_value().values_size() == 0) return out;
  const pb::Value& sys = field(frame, "systems").list_value().values(0);
  out.system_version = static_cast<int64_t>(num(sys, "version"));
  const pb::Value& shape = field(sys, "shape");
  if (shape.has_struct_value()) out.shape_version = static_cast<int64_t>(num(shape, "system_version"));
  const auto& errors = field(sys, "errors").list_value();
  if (errors.values_size() == 0) return out;
  out.present = true;
  out.error_version = static_cast<int64_t>(num(errors.values(0), "system_version"));
  out.position_error_mm = num(errors.values(0), "position_error_mm");
  out.count = static_cast<uint64_t>(num(errors.values(0), "count"));
  return out;
}

TEST_F(WebViewTest, LiveFramesCarryTheSystemVersionAndItChangesWithAnAppliedCalibration) {
  // The page keeps the error per version (before and after a calibration):
  // every frame says which registered version its shape was solved with and
  // its errors compared with. A tracker sees the sensor 3 mm off its
  // configured mount; a Calibrate with apply fits the mount and registers
  // version 2, which the bridge, and so the frames, go on with.
  const int domain = 174;
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "default",
      "sensors": [{"sensor_id": "aurora-1", "robot": "operative", "position_mm": [0, 0, 2]}]}]}})");
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.insert(args.end(), {"--record-max", "80", "--http", "127.0.0.1:0"});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  Page page(httpPort(dir_));
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver.out", dir_ / "driver.err");
  Process tracker({CCR_SIM_TRACKER, "--dds-domain", std::to_string(domain), "--sensor-id", "aurora-1",
                   "--sensor-position-mm", "0,0,2", "--perturb-mm", "0,3,0", "--noise-mm", "0.02",
                   "--rate-hz", "50", "--duration-s", "0"},
                  dir_ / "tracker.out", dir_ / "tracker.err");
  // Version 1 (the built-in system) until the calibration: the frames'
  // errors are the 3 mm offset; enough of them for the fit's samples.
  const Clock::time_point until = Clock::now() + seconds(static_cast<int>(60 * slowdown()));
  FrameError before;
  std::vector<double> before_mm, after_mm;
  while (Clock::now() < until) {
    const FrameError e = frameError(parseJson(page.read()));
    if (!e.present) continue;
    EXPECT_EQ(e.error_version, 1);
    EXPECT_EQ(e.system_version, 1);
    EXPECT_EQ(e.shape_version, 1);
    before = e;
    before_mm.push_back(e.position_error_mm);
    if (e.count >= 100) break;
  }
  ASSERT_GE(before.count, 100u) << ccrd.log() << readFile(dir_ / "tracker.err");
  EXPECT_NEAR(median(before_mm), 3.0, 0.3);

  Client client(ccrd.clientOptions());
  v1::CalibrateRequest request;
  request.set_system_id("default");
  request.add_fit("sensor");
  request.set_apply(true);
  v1::CalibrateResult result;
  grpc::Status status;
  // The page goes on reading while the fit runs (a page that stops reading is dropped).
  std::thread calibrate(
      [&] { status = client.calibrate(request, &result, nullptr, std::chrono::minutes(5)); });

  // The frames move to version 2 and never go back; its errors are the
  // calibrated model's (the fitted mount takes the 3 mm offset out).
  bool seen_two = false;
  int after_count = 0;
  std::string read_failure;
  while (Clock::now() < until + seconds(static_cast<int>(60 * slowdown()))) {
    std::string text;
    try {
      text = page.read();
    } catch (const std::exception& e) {
      read_failure = e.what();
      break;
    }
    const FrameError e = frameError(parseJson(text));
    if (!e.present) continue;
    if (seen_two) {
      EXPECT_EQ(e.error_version, 2) << "a frame went back to version " << e.error_version;
      EXPECT_EQ(e.system_version, 2);
    }
    if (e.error_version == 2) {
      seen_two = true;
      EXPECT_EQ(e.system_version, 2);
      EXPECT_EQ(e.shape_version, 2);
      after_mm.push_back(e.position_error_mm);
      if (++after_count >= 20) break;
    }
  }
  calibrate.join();
  EXPECT_EQ(read_failure, "") << ccrd.log();
  ASSERT_TRUE(status.ok()) << status.error_message() << ccrd.log();
  EXPECT_TRUE(result.applied()) << result.report_json();
  EXPECT_EQ(result.version(), 2);
  ASSERT_TRUE(seen_two) << ccrd.log();
  EXPECT_GE(after_count, 20);
  EXPECT_LT(median(after_mm), 1.0) << result.report_json();
  std::cout << "live frames' median error: version 1 " << median(before_mm) << " mm, version 2 "
            << median(after_mm) << " mm\n";
  driver.signal(SIGTERM);
  tracker.signal(SIGTERM);
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

/// A page that connects, opens its WebSocket and never reads again (a frozen
/// tab): a raw socket with a small receive buffer.
class StalledPage {
 public:
  explicit StalledPage(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    const int small = 4096;
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    const std::string upgrade =
        "GET /ws HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) +
        "\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
    EXPECT_EQ(::send(fd_, upgrade.data(), upgrade.size(), 0), static_cast<ssize_t>(upgrade.size()));
  }
  ~StalledPage() { ::close(fd_); }
  /// Reads what the server sent until it closes the connection (true), or
  /// for at most 3 s (false). Not only what is buffered: the server's close
  /// comes behind the data still in its send buffer, which moves as this
  /// reads, so an empty receive buffer alone does not mean the socket is open
  /// (a check of that kind failed once in CI with all 3 drops logged).
  bool closedByServer() {
    char buffer[65536];
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(3);
    while (std::chrono::steady_clock::now() < until) {
      pollfd p{fd_, POLLIN, 0};
      ::poll(&p, 1, 100);
      const ssize_t n = ::recv(fd_, buffer, sizeof buffer, MSG_DONTWAIT);
      if (n == 0) return true;
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return true;  // reset
    }
    return false;
  }

 private:
  int fd_ = -1;
};

TEST_F(WebViewTest, AStalledPageIsDroppedAndSlowsNeitherDdsNorGrpcNorOtherPages) {
  const int domain = 172;
  Ccrd ccrd(dir_, {"--dds", "--dds-domain", std::to_string(domain), "--http", "127.0.0.1:0"});
  ASSERT_TRUE(ccrd.ok());
  const int port = httpPort(dir_);
  BridgePeer peer(domain);
  LiveReader reader(port);
  Process driver(driverArgs(domain, 200, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 50; }, seconds(20))) << ccrd.log();

  // A gRPC client solving the default system by id, closed loop, timing each call.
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
    size_t shapes = 0, frames = 0;
    double bridge_ms = 0, bridge_p90_ms = 0, grpc_ms = 0, grpc_p90_ms = 0, seconds = 0;
  };
  auto measure = [&](std::chrono::milliseconds span) {
    Phase phase;
    const size_t first = peer.shapes.size();
    const Clock::time_point from = Clock::now();
    peer.collectFor(span);
    const Clock::time_point to = Clock::now();
    phase.seconds = std::chrono::duration<double>(to - from).count();
    phase.shapes = peer.shapes.size() - first;
    std::vector<double> latency;
    for (size_t k = first; k < peer.shapes.size(); ++k)
      latency.push_back((peer.shapes[k].received_ns - peer.shapes[k].actuation_ns) * 1e-6);
    phase.bridge_ms = median(latency);
    phase.bridge_p90_ms = quantile(latency, 0.9);
    std::vector<double> calls;
    {
      std::lock_guard<std::mutex> lock(grpc_mutex);
      for (const auto& [at, ms] : grpc_ms)
        if (at >= from && at < to) calls.push_back(ms);
    }
    phase.grpc_ms = median(calls);
    phase.grpc_p90_ms = quantile(calls, 0.9);
    phase.frames = reader.between(from, to);
    return phase;
  };
  const Phase alone = measure(milliseconds(2500));

  // Three frozen tabs.
  std::vector<std::unique_ptr<StalledPage>> stalled;
  for (int k = 0; k < 3; ++k) stalled.push_back(std::make_unique<StalledPage>(port));
  // ccrd gives a page 5 s to take a write (WebOptions::stall_limit_s); the
  // small buffers fill within a second.
  const Phase beside = measure(milliseconds(7000));
  grpc_stop = true;
  grpc_client.join();

  auto report = [](const char* what, const Phase& p) {
    std::cout << what << ": " << p.shapes / p.seconds << " shapes/s, driver-to-subscriber p50 " << p.bridge_ms
              << " ms p90 " << p.bridge_p90_ms << " ms, gRPC Solve p50 " << p.grpc_ms << " ms p90 "
              << p.grpc_p90_ms << " ms, reading page " << p.frames / p.seconds << " frames/s\n";
  };
  report("alone", alone);
  report("with 3 stalled pages", beside);
  const double slack = sanitizerBuild() ? 4.0 : 1.0;
  EXPECT_GT(beside.shapes / beside.seconds, 0.8 / slack * alone.shapes / alone.seconds);
  EXPECT_LT(beside.bridge_ms, 2.0 * alone.bridge_ms + 2.0 * slack);
  EXPECT_LT(beside.grpc_ms, 2.0 * alone.grpc_ms + 2.0 * slack);
  EXPECT_GT(beside.frames / beside.seconds, sanitizerBuild() ? 8.0 : 20.0) << "the reading page slowed down";
  EXPECT_EQ(grpc_errors.load(), 0);
  // Each stalled page was dropped (logged), its socket closed by ccrd.
  const std::string log = ccrd.log();
  size_t dropped = 0;
  for (size_t at = log.find("dropped: has not read for 5 s"); at != std::string::npos;
       at = log.find("dropped: has not read for 5 s", at + 1))
    ++dropped;
  EXPECT_EQ(dropped, 3u) << log;
  for (auto& page : stalled) EXPECT_TRUE(page->closedByServer());
  EXPECT_TRUE(peer.lastStateIs(ccr_RUNNING));
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
}

}  // namespace
}  // namespace ccr::test
