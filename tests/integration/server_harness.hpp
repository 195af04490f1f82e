// Test harness of the ccrd integration tests: starts the real ccrd binary
// as a process on a free loopback port (127.0.0.1:0, the port read back from
// --ready-file), runs the other binaries, and compares results.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/v1/ccr.pb.h"
#include "ccr_client.hpp"
#include "sanitizer_build.hpp"

extern char** environ;

namespace ccr::test {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

/// The sanitizer build (sanitizerBuild()) runs the solver 10-30 times
/// slower: tests shorten their loads and widen their timing bounds by this.
inline double slowdown() { return sanitizerBuild() ? 20.0 : 1.0; }

inline std::string readFile(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

inline void writeFile(const fs::path& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary);
  file << text;
}

inline std::string dataFile(const std::string& name) { return std::string(CCR_TEST_DATA_DIR) + "/" + name; }

/// A child process with stdout and stderr in files.
class Process {
 public:
  Process() = default;
  Process(const std::vector<std::string>& argv, const fs::path& out, const fs::path& err) {
    start(argv, out, err);
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;
  ~Process() {
    if (running()) {
      ::kill(pid_, SIGKILL);
      wait(std::chrono::seconds(10));
    }
  }

  void start(const std::vector<std::string>& argv, const fs::path& out, const fs::path& err) {
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    std::vector<char*> args;
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const int rc = posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) pid_ = -1;
    exited_ = false;
  }

  bool running() {
    if (pid_ <= 0 || exited_) return false;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      exited_ = true;
      status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      return false;
    }
    return true;
  }

  /// Exit status (128 + signal when killed), or -1 on timeout.
  int wait(std::chrono::milliseconds timeout) {
    const Clock::time_point until = Clock::now() + timeout;
    while (running()) {
      if (Clock::now() >= until) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return exited_ ? status_ : -1;
  }

  void signal(int sig) {
    if (running()) ::kill(pid_, sig);
  }
  pid_t pid() const { return pid_; }

 private:
  pid_t pid_ = -1;
  bool exited_ = false;
  int status_ = -1;
};

/// A ccrd process on 127.0.0.1 with a free port.
class Ccrd {
 public:
  Ccrd(const fs::path& dir, const std::vector<std::string>& extra, const std::string& name = "ccrd")
      : dir_(dir), name_(name) {
    const fs::path ready = dir / (name + ".ready");
    fs::remove(ready);
    // Metrics off unless a test asks (--metrics-listen 127.0.0.1:0 in extra):
    // their HTTP server takes a second and a half to stop.
    std::vector<std::string> argv = {CCRD_BIN, "--listen",     "127.0.0.1:0", "--metrics-listen",
                                     "",       "--ready-file", ready.string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    process_.start(argv, dir / (name + ".out"), dir / (name + ".err"));
    const Clock::time_point until = Clock::now() + std::chrono::seconds(sanitizerBuild() ? 120 : 30);
    while (Clock::now() < until) {
      if (fs::exists(ready)) {
        std::istringstream ports(readFile(ready));
        ports >> grpc_port_ >> metrics_port_;
        if (grpc_port_ > 0) return;
      }
      if (!process_.running()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ADD_FAILURE() << "ccrd did not start; its stderr:\n" << log();
  }

  bool ok() const { return grpc_port_ > 0; }
  std::string target() const { return "127.0.0.1:" + std::to_string(grpc_port_); }
  int metricsPort() const { return metrics_port_; }
  std::string log() const { return readFile(dir_ / (name_ + ".err")); }
  Process& process() { return process_; }

  ClientOptions clientOptions() const {
    ClientOptions o;
    o.target = target();
    o.timeout = std::chrono::milliseconds(static_cast<int>(60000 * slowdown()));
    return o;
  }

  /// SIGTERM and the exit status (-1 if it did not stop in time).
  int stop(std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
    process_.signal(SIGTERM);
    return process_.wait(timeout);
  }

 private:
  fs::path dir_;
  std::string name_;
  Process process_;
  int grpc_port_ = 0;
  int metrics_port_ = 0;
};

/// Runs a binary to completion: exit status, stdout, stderr.
struct ProgramRun {
  int status = -1;
  std::string out, err;
};

inline ProgramRun runProgram(const fs::path& dir, const std::vector<std::string>& argv,
                             std::chrono::milliseconds timeout = std::chrono::seconds(300)) {
  static int counter = 0;
  const std::string stem = "run" + std::to_string(++counter);
  ProgramRun run;
  {
    Process p(argv, dir / (stem + ".out"), dir / (stem + ".err"));
    run.status = p.wait(timeout);
  }
  run.out = readFile(dir / (stem + ".out"));
  run.err = readFile(dir / (stem + ".err"));
  return run;
}

/// A throwaway self-signed certificate for 127.0.0.1 / localhost.
inline void makeCertificate(const fs::path& dir, const std::string& name, const std::string& common_name) {
  const ProgramRun run =
      runProgram(dir, {"/usr/bin/openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                       "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", (dir / (name + ".key")).string(),
                       "-out", (dir / (name + ".pem")).string(), "-days", "1", "-subj", "/CN=" + common_name,
                       "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"});
  ASSERT_EQ(run.status, 0) << run.err;
}

/// The JSON document parsed, for comparisons with a numeric tolerance.
inline google::protobuf::Value parseJson(const std::string& text) {
  google::protobuf::Value value;
  EXPECT_TRUE(google::protobuf::util::JsonStringToMessage(text, &value).ok()) << text;
  return value;
}

inline void expectJsonNear(const google::protobuf::Value& a, const google::protobuf::Value& b, double tol,
                           const std::string& path) {
  ASSERT_EQ(a.kind_case(), b.kind_case()) << path;
  switch (a.kind_case()) {
    case google::protobuf::Value::kNumberValue:
      EXPECT_NEAR(a.number_value(), b.number_value(), tol * (1 + std::abs(a.number_value()))) << path;
      break;
    case google::protobuf::Value::kListValue:
      ASSERT_EQ(a.list_value().values_size(), b.list_value().values_size()) << path;
      for (int i = 0; i < a.list_value().values_size(); ++i)
        expectJsonNear(a.list_value().values(i), b.list_value().values(i), tol,
                       path + "[" + std::to_string(i) + "]");
      break;
    case google::protobuf::Value::kStructValue:
      ASSERT_EQ(a.struct_value().fields_size(), b.struct_value().fields_size()) << path;
      for (const auto& [key, value] : a.struct_value().fields()) {
        ASSERT_TRUE(b.struct_value().fields().count(key)) << path << "." << key;
        expectJsonNear(value, b.struct_value().fields().at(key), tol, path + "." + key);
      }
      break;
    default:
      EXPECT_EQ(a.DebugString(), b.DebugString()) << path;
  }
}

/// The document without its wall-clock fields (they differ run to run).
inline google::protobuf::Value withoutTimes(google::protobuf::Value v) {
  for (const char* key : {"time_s", "time_us", "samples_per_s"})
    v.mutable_struct_value()->mutable_fields()->erase(key);
  return v;
}

/// A per-test scratch folder, removed afterwards.
class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("ccr_server_test_" + std::to_string(::getpid()) + "_" +
                                        info->test_suite_name() + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  fs::path dir_;
};

/// The library's own answer for a case file: what every server answer must equal.
struct LibraryAnswer {
  CaseSpec spec;
  std::unique_ptr<System> system;
  std::unique_ptr<Workspace> workspace;
  std::vector<Actuation> q;
  SolveSummary summary;
  v1::SolveResult result;
};

inline LibraryAnswer librarySolve(const CaseSpec& spec) {
  LibraryAnswer a;
  a.spec = spec;
  a.system = std::make_unique<System>(System::build(spec));
  a.workspace = std::make_unique<Workspace>(*a.system);
  a.q = a.system->nominalActuation();
  a.summary = solve(*a.system, a.q, spec.solver, *a.workspace);
  a.result = solutionToProto(extractSolution(*a.system, a.q, spec.solver, *a.workspace, spec.shape_points));
  return a;
}

/// The two results describe the same equilibrium: tips, shapes and coupling
/// wrenches within tol (mm, rad, N, N*mm; relative for large wrenches).
inline void expectSameEquilibrium(const v1::SolveResult& expected, const v1::SolveResult& actual, double tol,
                                  const std::string& what) {
  ASSERT_EQ(expected.converged(), actual.converged()) << what;
  ASSERT_EQ(expected.robots_size(), actual.robots_size()) << what;
  auto near = [&](const google::protobuf::RepeatedField<double>& a,
                  const google::protobuf::RepeatedField<double>& b, const std::string& field) {
    ASSERT_EQ(a.size(), b.size()) << what << " " << field;
    for (int i = 0; i < a.size(); ++i)
      EXPECT_NEAR(a.Get(i), b.Get(i), tol * (1.0 + std::abs(a.Get(i))))
          << what << " " << field << "[" << i << "]";
  };
  for (int r = 0; r < expected.robots_size(); ++r) {
    const auto& e = expected.robots(r);
    const auto& a = actual.robots(r);
    EXPECT_EQ(e.name(), a.name());
    near(e.tip().position_mm(), a.tip().position_mm(), "robots[" + std::to_string(r) + "].tip.position_mm");
    near(e.tip().orientation_wxyz(), a.tip().orientation_wxyz(),
         "robots[" + std::to_string(r) + "].tip.orientation");
    ASSERT_EQ(e.shape_size(), a.shape_size());
    for (int s = 0; s < e.shape_size(); ++s)
      near(e.shape(s).position_mm(), a.shape(s).position_mm(), "shape position");
  }
  ASSERT_EQ(expected.couplings_size(), actual.couplings_size());
  for (int c = 0; c < expected.couplings_size(); ++c) {
    near(expected.couplings(c).force_n(), actual.couplings(c).force_n(), "coupling force");
    near(expected.couplings(c).moment_nmm(), actual.couplings(c).moment_nmm(), "coupling moment");
  }
}

/// The JSON of a result without what differs from run to run (wall time)
/// and what only a server reports (warm_start).
inline std::string comparableJson(v1::SolveResult result) {
  result.clear_solve_time_us();
  result.clear_warm_start();
  return solveResultToJson(result);
}

/// A case file's message with every robot's insertion moved by delta_mm.
inline v1::Case shifted(v1::Case message, double delta_mm) {
  for (auto& robot : *message.mutable_robots())
    robot.mutable_actuation()->set_insertion_mm(robot.actuation().insertion_mm() + delta_mm);
  return message;
}

inline v1::Case caseMessage(const std::string& file) { return caseMessageFromJson(readFile(dataFile(file))); }

/// A case whose cold solve takes long (fine steps): for deadlines,
/// cancellation, admission and draining. Each LM iteration stays short.
/// A solve's time grows as 1/step, and the first solve in a fresh workspace
/// also pays for touching its buffers; the default step keeps the solves
/// many times longer than the tests' 20-50 ms stops, even on a fast machine
/// in Release.
inline v1::Case slowCase(double max_step_mm = 0.003) {
  v1::Case message = caseMessage("paper-supportive.json");
  message.mutable_solver()->set_max_step_mm(max_step_mm);
  return message;
}

/// GET http://127.0.0.1:port/path (HTTP/1.0), the whole response ("" on failure).
inline std::string httpGet(int port, const std::string& path) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return "";
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string response;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0) {
    const std::string request = "GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
    if (::send(fd, request.data(), request.size(), 0) == static_cast<ssize_t>(request.size())) {
      char buffer[4096];
      for (ssize_t n; (n = ::recv(fd, buffer, sizeof buffer, 0)) > 0;)
        response.append(buffer, static_cast<size_t>(n));
    }
  }
  ::close(fd);
  return response;
}

/// A number in ccr-load's report: "NAME": {... "KEY": x ...} or "NAME": x.
inline double loadFigure(const std::string& report, const std::string& name, const std::string& key = "") {
  const std::string pattern = key.empty() ? "\"" + name + "\": ([0-9.eE+-]+)"
                                          : "\"" + name + "\": \\{[^}]*\"" + key + "\": ([0-9.eE+-]+)";
  std::smatch match;
  return std::regex_search(report, match, std::regex(pattern)) ? std::stod(match[1]) : -1.0;
}

}  // namespace ccr::test
