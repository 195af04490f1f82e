// The analysis commands of the `ccr` binary as processes (docs/cli.md
// `ccr jacobian`, `ccr ik`, `ccr workspace`; and `ccr dexterity`, `ccr
// report`): JSON keys and shapes (parsed with protobuf's JSON parser into a
// google.protobuf.Struct), exit status, CSV and SVG files (SVG parsed as XML
// by python3's xml.dom.minidom when python3 is there, and by a small
// well-formedness check always), bad input exit 2 naming the flag or field.
#include <fcntl.h>
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/solver.hpp"
#include "sanitizer_build.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
using google::protobuf::ListValue;
using google::protobuf::Struct;
using google::protobuf::Value;

using ccr::test::sanitizerBuild;

std::string slurp(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

const std::string kPaper = std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json";

/// The paper's case with limits around its planar study, as a JSON document.
std::string paperWithLimits(const std::string& operative_insertion = "[60, 140]") {
  std::string text = slurp(kPaper);
  // The first "actuation": {...} of each robot gets limits after it.
  size_t at = 0;
  for (const std::string& limits :
       {std::string(R"(, "actuation_limits": {"insertion_mm": )") + operative_insertion + "}",
        std::string(R"(, "actuation_limits": {"insertion_mm": [20, 80]})")}) {
    at = text.find("\"actuation\"", at);
    at = text.find('}', at) + 1;
    text.insert(at, limits);
  }
  return text;
}

struct ProcessRun {
  int exit_status = -1;
  std::string out, err;
};

class AnalysisCli : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string pattern = (fs::temp_directory_path() / "ccr_analysis_cli_XXXXXX").string();
    ASSERT_NE(mkdtemp(pattern.data()), nullptr);
    dir_ = pattern;
  }
  void TearDown() override {
    std::error_code ignored;
    fs::remove_all(dir_, ignored);
  }

  std::string write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name, std::ios::binary) << text;
    return (dir_ / name).string();
  }

  ProcessRun run(const std::vector<std::string>& args) {
    const fs::path out = dir_ / "stdout", err = dir_ / "stderr";
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&actions, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&actions, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> words = {CCR_CLI};
    words.insert(words.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& w : words) argv.push_back(w.data());
    argv.push_back(nullptr);
    pid_t pid = 0;
    ProcessRun r;
    const int spawned = posix_spawn(&pid, CCR_CLI, &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    EXPECT_EQ(spawned, 0);
    if (spawned != 0) return r;
    int status = 0;
    waitpid(pid, &status, 0);
    r.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    return r;
  }

  /// Exit 2, nothing on stdout, one stderr line naming `field`.
  void expectBad(const std::vector<std::string>& args, const std::string& field) {
    const ProcessRun r = run(args);
    EXPECT_EQ(r.exit_status, 2) << r.err << r.out.substr(0, 200);
    EXPECT_EQ(r.out, "");
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(field), std::string::npos) << "stderr does not name " << field << ": " << r.err;
  }

  fs::path dir_;
};

Struct parse(const std::string& json) {
  Struct s;
  const auto status = google::protobuf::util::JsonStringToMessage(json, &s);
  EXPECT_TRUE(status.ok()) << status.ToString() << "\n" << json.substr(0, 400);
  return s;
}

const Value& field(const Struct& s, const std::string& name) {
  static const Value kMissing;
  const auto it = s.fields().find(name);
  EXPECT_NE(it, s.fields().end()) << "no key \"" << name << "\"";
  return it == s.fields().end() ? kMissing : it->second;
}

std::vector<double> numbers(const Value& v) {
  std::vector<double> out;
  for (const Value& x : v.list_value().values()) out.push_back(x.number_value());
  return out;
}

/// Tags balance and nest (our own SVG never needs more).
bool wellFormed(const std::string& text) {
  std::vector<std::string> open;
  for (size_t at = text.find('<'); at != std::string::npos; at = text.find('<', at + 1)) {
    const size_t end = text.find('>', at);
    if (end == std::string::npos) return false;
    const std::string tag = text.substr(at + 1, end - at - 1);
    if (tag.empty() || tag[0] == '?' || tag[0] == '!') continue;
    if (tag[0] == '/') {
      if (open.empty() || open.back() != tag.substr(1)) return false;
      open.pop_back();
    } else if (tag.back() != '/') {
      open.push_back(tag.substr(0, tag.find_first_of(" \t\n")));
    }
  }
  return open.empty() && text.find("<svg") != std::string::npos;
}

/// 1 parsed by python3's XML parser, 0 rejected, -1 no python3 here.
int pythonParsesXml(const std::string& path) {
  if (std::system("python3 -c 'import xml.dom.minidom' >/dev/null 2>&1") != 0) return -1;
  const std::string command =
      "python3 -c 'import sys, xml.dom.minidom; d = xml.dom.minidom.parse(sys.argv[1]); "
      "sys.exit(0 if d.documentElement.tagName == \"svg\" else 1)' '" +
      path + "' >/dev/null 2>&1";
  return std::system(command.c_str()) == 0 ? 1 : 0;
}

void expectSvg(const std::string& path) {
  ASSERT_TRUE(fs::exists(path)) << path;
  EXPECT_TRUE(wellFormed(slurp(path))) << path;
  EXPECT_NE(pythonParsesXml(path), 0) << path << " is not XML";
}

// ------------------------------------------------------------ jacobian

TEST_F(AnalysisCli, JacobianPrintsTheContractShapeAndTheLibraryNumbers) {
  const ProcessRun r = run({"jacobian", kPaper});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(r.err, "");
  const Struct j = parse(r.out);
  EXPECT_TRUE(field(j, "converged").bool_value());
  std::vector<std::string> rows, columns;
  for (const Value& v : field(j, "rows").list_value().values()) rows.push_back(v.string_value());
  for (const Value& v : field(j, "columns").list_value().values()) columns.push_back(v.string_value());
  EXPECT_EQ(rows, (std::vector<std::string>{"px", "py", "pz", "rx", "ry", "rz"}));
  EXPECT_EQ(columns, (std::vector<std::string>{"operative.insertion_mm", "operative.rotation_rad",
                                               "operative.curvature_per_mm", "supportive.insertion_mm",
                                               "supportive.rotation_rad", "supportive.curvature_per_mm"}));
  const ccr::CaseSpec spec = ccr::loadCaseFile(kPaper);
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  ccr::solve(system, system.nominalActuation(), spec.solver, ws);
  const ccr::TipJacobian exact = ccr::tipJacobian(system, system.nominalActuation(), spec.solver, ws);
  const auto& jac = field(j, "jacobian").list_value().values();
  const auto& com = field(j, "compliance").list_value().values();
  ASSERT_EQ(jac.size(), 6);
  ASSERT_EQ(com.size(), 6);
  for (int row = 0; row < 6; ++row) {
    const std::vector<double> a = numbers(jac[row]), c = numbers(com[row]);
    ASSERT_EQ(a.size(), 6u);
    ASSERT_EQ(c.size(), 6u);
    for (int col = 0; col < 6; ++col) {
      EXPECT_NEAR(a[col], exact.actuation(row, col), 1e-9 * (1.0 + std::abs(exact.actuation(row, col))));
      EXPECT_NEAR(c[col], exact.compliance(row, col), 1e-9 * (1.0 + std::abs(exact.compliance(row, col))));
    }
  }
}

TEST_F(AnalysisCli, JacobianOfAnotherTipAndBadTip) {
  const ProcessRun r = run({"jacobian", kPaper, "--tip", "supportive"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(field(parse(r.out), "robot").string_value(), "supportive");
  expectBad({"jacobian", kPaper, "--tip", "nobody"}, "--tip");
  expectBad({"jacobian", kPaper, "--frobnicate", "1"}, "--frobnicate");
}

TEST_F(AnalysisCli, JacobianOfAnUnconvergedSolveExits3) {
  std::string text = slurp(kPaper);
  text.insert(text.rfind('}'), R"(, "solver": {"max_iterations": 1, "max_continuation_steps": 1})");
  const ProcessRun r = run({"jacobian", write("capped.json", text)});
  EXPECT_EQ(r.exit_status, 3) << r.err;
  EXPECT_FALSE(field(parse(r.out), "converged").bool_value());
}

// ------------------------------------------------------------ ik

TEST_F(AnalysisCli, IkReachesANearbyTargetAndSolveAgrees) {
  const std::string case_path = write("limits.json", paperWithLimits());
  // The nominal tip is (-64.485, 0, 166.462) mm; aim a few mm away, off the plane.
  const ProcessRun r = run({"ik", case_path, "--target-position-mm", "-60,3,170"});
  ASSERT_EQ(r.exit_status, 0) << r.err << r.out;
  const Struct s = parse(r.out);
  EXPECT_TRUE(field(s, "converged").bool_value());
  EXPECT_LE(field(s, "position_error_mm").number_value(), 1e-3);
  EXPECT_EQ(field(s, "orientation_error_rad").number_value(), 0.0);
  const std::vector<double> tip = numbers(field(s, "tip_position_mm"));
  ASSERT_EQ(tip.size(), 3u);
  EXPECT_NEAR(tip[0], -60, 1e-3);
  EXPECT_NEAR(tip[1], 3, 1e-3);
  EXPECT_NEAR(tip[2], 170, 1e-3);
  EXPECT_GT(field(s, "iterations").number_value(), 0);
  // Re-solve the answer with `ccr solve` (cold, the assembly path).
  ccr::CaseSpec spec = ccr::loadCaseFile(case_path);
  const Struct& actuation = field(s, "actuation").struct_value();
  for (ccr::RobotSpec& robot : spec.robots) {
    const Struct& a = field(actuation, robot.name).struct_value();
    robot.actuation.insertion_mm = field(a, "insertion_mm").number_value();
    robot.actuation.rotation_rad = field(a, "rotation_rad").number_value();
    robot.actuation.curvature_per_mm = field(a, "curvature_per_mm").number_value();
    EXPECT_GE(robot.actuation.insertion_mm, robot.limits.insertion_mm->lo);
    EXPECT_LE(robot.actuation.insertion_mm, robot.limits.insertion_mm->hi);
  }
  const ProcessRun solved = run({"solve", write("answer.json", ccr::caseToJson(spec))});
  ASSERT_EQ(solved.exit_status, 0) << solved.err;
  const Struct result = parse(solved.out);
  const auto& robots = field(result, "robots").list_value().values();
  ASSERT_FALSE(robots.empty());
  const std::vector<double> p =
      numbers(field(field(robots[0].struct_value(), "tip").struct_value(), "position_mm"));
  EXPECT_NEAR(p[0], -60, 1e-3);
  EXPECT_NEAR(p[1], 3, 1e-3);
  EXPECT_NEAR(p[2], 170, 1e-3);
}

TEST_F(AnalysisCli, IkWithOrientationAndWithSomeInputsFree) {
  const std::string case_path = write("limits.json", paperWithLimits());
  // Only the operative's insertion and knob: in-plane targets only.
  ProcessRun r = run({"ik", case_path, "--target-position-mm", "-60,0,172", "--free",
                      "operative.insertion_mm,operative.curvature_per_mm"});
  ASSERT_EQ(r.exit_status, 0) << r.err << r.out;
  Struct s = parse(r.out);
  const Struct& supportive = field(field(s, "actuation").struct_value(), "supportive").struct_value();
  EXPECT_EQ(field(supportive, "insertion_mm").number_value(), 40.0);  // not free: untouched
  // The nominal pose itself as a target, from the nominal actuation: no motion.
  r = run({"ik", case_path, "--target-position-mm", "-64.484836415101924,0,166.46167890143576",
           "--target-orientation-wxyz", "0.98318849447686851,0,0.18259349475901013,0"});
  ASSERT_EQ(r.exit_status, 0) << r.err << r.out;
  s = parse(r.out);
  EXPECT_LE(field(s, "orientation_error_rad").number_value(), 1e-6);
}

TEST_F(AnalysisCli, IkUnreachableTargetExits3WithTheClosestPoint) {
  const std::string case_path = write("limits.json", paperWithLimits());
  const ProcessRun r = run({"ik", case_path, "--target-position-mm", "0,0,2000", "--restarts", "0"});
  EXPECT_EQ(r.exit_status, 3) << r.err;
  const Struct s = parse(r.out);
  EXPECT_FALSE(field(s, "converged").bool_value());
  // Far beyond 140 + 97 mm of catheter; the error is the reported tip's.
  const double error = field(s, "position_error_mm").number_value();
  EXPECT_GT(error, 1700.0);
  const std::vector<double> tip = numbers(field(s, "tip_position_mm"));
  ASSERT_EQ(tip.size(), 3u);
  EXPECT_NEAR(error, std::sqrt(tip[0] * tip[0] + tip[1] * tip[1] + (2000 - tip[2]) * (2000 - tip[2])), 1e-9);
  EXPECT_GT(tip[2], 200.0);  // well on its way up
  const Struct& operative = field(field(s, "actuation").struct_value(), "operative").struct_value();
  EXPECT_LE(field(operative, "insertion_mm").number_value(), 140.0);
}

TEST_F(AnalysisCli, IkAtItsTimeLimitAnswersWithAPointASolveConfirms) {
  // Cut short by --time-limit-ms, the answer is the
  // closest point a cold solve confirmed by then (the start's, or the end
  // of the first run's once its cold check is in), CANCELLED, exit 3: `ccr
  // solve` at the printed actuation gives the printed tip.
  const std::string case_path = write("limits.json", paperWithLimits());
  // Unreachable: a far target's search (a run, 729 restart seeds, 6
  // restarts) takes over a second; the sanitizers' build is ten times slower.
  const std::string limit_ms = sanitizerBuild() ? "150" : "15";
  const ProcessRun r =
      run({"ik", case_path, "--target-position-mm", "0,0,2000", "--time-limit-ms", limit_ms});
  EXPECT_EQ(r.exit_status, 3) << r.err << r.out;
  const Struct s = parse(r.out);
  EXPECT_FALSE(field(s, "converged").bool_value());
  EXPECT_EQ(field(s, "termination").string_value(), "CANCELLED");
  ccr::CaseSpec spec = ccr::loadCaseFile(case_path);
  const Struct& actuation = field(s, "actuation").struct_value();
  for (ccr::RobotSpec& robot : spec.robots) {
    const Struct& a = field(actuation, robot.name).struct_value();
    robot.actuation.insertion_mm = field(a, "insertion_mm").number_value();
    robot.actuation.rotation_rad = field(a, "rotation_rad").number_value();
    robot.actuation.curvature_per_mm = field(a, "curvature_per_mm").number_value();
  }
  const ProcessRun solved = run({"solve", write("answer.json", ccr::caseToJson(spec))});
  ASSERT_EQ(solved.exit_status, 0) << solved.err;
  const Struct result = parse(solved.out);
  const auto& robots = field(result, "robots").list_value().values();
  ASSERT_FALSE(robots.empty());
  const std::vector<double> p =
      numbers(field(field(robots[0].struct_value(), "tip").struct_value(), "position_mm"));
  const std::vector<double> tip = numbers(field(s, "tip_position_mm"));
  ASSERT_EQ(p.size(), 3u);
  ASSERT_EQ(tip.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(p[i], tip[i], 1e-6) << i;
  const double error = std::hypot(0 - tip[0], 0 - tip[1], 2000 - tip[2]);
  EXPECT_NEAR(field(s, "position_error_mm").number_value(), error, 1e-9);
  // Without the limit the same search goes on well past it.
  const ProcessRun unlimited = run({"ik", case_path, "--target-position-mm", "0,0,2000"});
  const Struct u = parse(unlimited.out);
  EXPECT_EQ(field(u, "termination").string_value(), "UNREACHABLE");
  EXPECT_GT(field(u, "time_us").number_value(), 1e3 * std::stod(limit_ms));
  expectBad({"ik", case_path, "--target-position-mm", "0,0,100", "--time-limit-ms", "0"}, "--time-limit-ms");
}

TEST_F(AnalysisCli, IkBadInputNamesTheFlagOrField) {
  const std::string case_path = write("limits.json", paperWithLimits());
  expectBad({"ik", case_path, "--target-position-mm", "0,0,100", "--free", "operative.twist"}, "--free");
  expectBad({"ik", case_path, "--target-position-mm", "0,0,100", "--free", "nobody"}, "--free");
  expectBad({"ik", case_path, "--target-position-mm", "0,nan,100"}, "--target-position-mm");
  expectBad({"ik", case_path, "--target-position-mm", "0,100"}, "--target-position-mm");
  expectBad({"ik", case_path, "--target-position-mm", "0,0,100", "--target-orientation-wxyz", "0,0,0,0"},
            "--target-orientation-wxyz");
  expectBad({"ik", case_path}, "--target-position-mm");
  expectBad({"ik", write("empty.json", paperWithLimits("[90, 80]")), "--target-position-mm", "0,0,100"},
            "robots[0].actuation_limits.insertion_mm");
}

// ------------------------------------------------------------ workspace

TEST_F(AnalysisCli, WorkspaceCountsCsvAndSvg) {
  const std::string case_path = write("limits.json", paperWithLimits());
  const std::string csv = (dir_ / "tips.csv").string(), svg = (dir_ / "section.svg").string();
  const int samples = sanitizerBuild() ? 27 : 300;
  const ProcessRun r = run({"workspace", case_path, "--samples", std::to_string(samples), "--vary",
                            "operative.insertion_mm,operative.curvature_per_mm,supportive.insertion_mm",
                            "--csv", csv, "--svg", svg});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(r.err, "") << "no progress bar when stderr is not a terminal";
  const Struct w = parse(r.out);
  const double taken = field(w, "samples").number_value(), converged = field(w, "converged").number_value();
  EXPECT_EQ(taken, samples);
  EXPECT_EQ(converged + field(w, "not_converged").number_value(), taken);
  const std::vector<double> lo = numbers(field(field(w, "bounds_mm").struct_value(), "min"));
  const std::vector<double> hi = numbers(field(field(w, "bounds_mm").struct_value(), "max"));
  ASSERT_EQ(lo.size(), 3u);
  ASSERT_EQ(hi.size(), 3u);
  EXPECT_GE(field(w, "volume_mm3").number_value(), 0.0);
  // CSV: one x,y,z per converged sample, inside the bounds.
  std::istringstream lines(slurp(csv));
  std::string line;
  int rows = 0;
  while (std::getline(lines, line)) {
    double x, y, z;
    char c1, c2;
    std::istringstream row(line);
    ASSERT_TRUE(row >> x >> c1 >> y >> c2 >> z) << line;
    EXPECT_EQ(c1, ',');
    EXPECT_EQ(c2, ',');
    EXPECT_GE(x, lo[0] - 1e-6);
    EXPECT_LE(x, hi[0] + 1e-6);
    ++rows;
  }
  EXPECT_EQ(rows, converged);
  expectSvg(svg);
  const std::string doc = slurp(svg);
  EXPECT_NE(doc.find("operative alone"), std::string::npos);
  EXPECT_NE(doc.find("cooperative (CCR)"), std::string::npos);
  EXPECT_NE(doc.find("x (mm)"), std::string::npos);
}

TEST_F(AnalysisCli, WorkspaceDefaultCallAnswersEverySampleColdOrListsIt) {
  // Every input free, the case's default limits. Each
  // sample is a cold solve (any thread count: the same tips); a sample
  // without an equilibrium is listed with its residual and actuation.
  const int samples = sanitizerBuild() ? 8 : 60;
  const std::string one = (dir_ / "one.csv").string(), two = (dir_ / "two.csv").string();
  const std::string svg = (dir_ / "region.svg").string();
  const ProcessRun r = run({"workspace", kPaper, "--samples", std::to_string(samples), "--threads", "1",
                            "--csv", one, "--svg", svg});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const Struct w = parse(r.out);
  EXPECT_EQ(field(w, "samples").number_value(), samples);
  EXPECT_EQ(field(w, "cold_solves").number_value(), samples);
  EXPECT_EQ(field(w, "grid").struct_value().fields_size(), 6);
  EXPECT_EQ(w.fields().count("answer"), 0u);  // the default: cold
  const double missing = field(w, "not_converged").number_value();
  if (missing > 0) {
    const auto& list = field(w, "unanswered").list_value().values();
    ASSERT_EQ(static_cast<double>(list.size()), missing);
    for (const Value& u : list) {
      EXPECT_GT(field(u.struct_value(), "residual_position_mm").number_value(), 0.0);
      EXPECT_EQ(field(u.struct_value(), "actuation").struct_value().fields_size(), 2);
    }
  } else {
    EXPECT_EQ(w.fields().count("unanswered"), 0u);
  }
  const ProcessRun r2 =
      run({"workspace", kPaper, "--samples", std::to_string(samples), "--threads", "2", "--csv", two});
  ASSERT_EQ(r2.exit_status, 0) << r2.err;
  EXPECT_EQ(slurp(one), slurp(two));
  // The plot: a density of cells and their outline, not only points.
  expectSvg(svg);
  const std::string doc = slurp(svg);
  EXPECT_NE(doc.find("samples per cell"), std::string::npos);
  EXPECT_NE(doc.find("fill-opacity"), std::string::npos);
  EXPECT_NE(doc.find("<rect x="), std::string::npos);
  EXPECT_NE(doc.find("outline"), std::string::npos);
  EXPECT_NE(doc.find("<polyline"), std::string::npos);
  // Continuation instead, on request, says so.
  const ProcessRun follow = run({"workspace", kPaper, "--samples", "8", "--answer", "follow-path"});
  ASSERT_EQ(follow.exit_status, 0) << follow.err;
  EXPECT_EQ(field(parse(follow.out), "answer").string_value(), "FOLLOW_PATH");
  expectBad({"workspace", kPaper, "--answer", "warm"}, "--answer");
  expectBad({"workspace", kPaper, "--threads", "0"}, "--threads");
}

TEST_F(AnalysisCli, WorkspaceOfTheCcrIsWiderThanOfOneCatheter) {
  const std::string case_path = write("limits.json", paperWithLimits());
  const std::string samples = sanitizerBuild() ? "27" : "400";
  const ProcessRun ccr = run({"workspace", case_path, "--samples", samples, "--vary",
                              "operative.insertion_mm,operative.curvature_per_mm,supportive.insertion_mm"});
  const ProcessRun one = run({"workspace", case_path, "--samples", samples, "--robot", "operative", "--vary",
                              "operative.insertion_mm,operative.curvature_per_mm"});
  ASSERT_EQ(ccr.exit_status, 0) << ccr.err;
  ASSERT_EQ(one.exit_status, 0) << one.err;
  auto width = [&](const ProcessRun& r) {
    const Struct w = parse(r.out);
    const Struct& b = field(w, "bounds_mm").struct_value();
    return numbers(field(b, "max"))[0] - numbers(field(b, "min"))[0];
  };
  EXPECT_GT(width(ccr), width(one));
}

TEST_F(AnalysisCli, WorkspaceBadInput) {
  expectBad({"workspace", kPaper, "--samples", "0"}, "--samples");
  expectBad({"workspace", kPaper, "--samples", "10000001"}, "--samples");
  expectBad({"workspace", kPaper, "--samples", "many"}, "--samples");
  expectBad({"workspace", kPaper, "--robot", "nobody"}, "--robot");
  expectBad({"workspace", kPaper, "--vary", "operative.twist"}, "--vary");
  expectBad({"workspace", kPaper, "--csv", (dir_ / "no" / "such" / "dir.csv").string()}, "--csv");
}

// ------------------------------------------------------------ dexterity

TEST_F(AnalysisCli, DexterityCcrReachesARangeOneCatheterOneDirection) {
  const std::string case_path = write("limits.json", paperWithLimits());
  // The point: the operative alone's tip at the nominal actuation.
  const ccr::CaseSpec single_spec = ccr::singleRobotCase(ccr::loadCaseFile(case_path), "operative");
  const ccr::System single = ccr::System::build(single_spec);
  ccr::Workspace ws(single);
  ccr::solve(single, single.nominalActuation(), single_spec.solver, ws);
  const ccr::Vec3 p = ccr::extractSolution(single, single.nominalActuation(), single_spec.solver, ws, 0)
                          .robots[0]
                          .tip.position_mm;
  char point[128];
  std::snprintf(point, sizeof point, "%.17g,%.17g,%.17g", p.x(), p.y(), p.z());
  const std::string svg = (dir_ / "dexterity.svg").string();
  const ProcessRun r = run({"dexterity", case_path, "--point-mm", point, "--samples", "12", "--vary",
                            "supportive.insertion_mm,supportive.curvature_per_mm", "--free",
                            "operative.insertion_mm,operative.curvature_per_mm", "--svg", svg});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const Struct d = parse(r.out);
  const auto& directions = field(d, "directions").list_value().values();
  EXPECT_EQ(static_cast<double>(directions.size()), field(d, "converged").number_value());
  ASSERT_GE(directions.size(), 2);
  for (const Value& v : directions) {
    const std::vector<double> u = numbers(v);
    ASSERT_EQ(u.size(), 3u);
    EXPECT_NEAR(std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]), 1.0, 1e-9);
  }
  EXPECT_GT(field(d, "cone_half_angle_deg").number_value(), 1.0);
  const Struct& one = field(d, "single_robot").struct_value();
  EXPECT_TRUE(field(one, "converged").bool_value());
  expectSvg(svg);

  // One catheter alone: nothing redundant, one direction, a zero cone.
  const ProcessRun alone =
      run({"dexterity", write("single.json", ccr::caseToJson(single_spec)), "--point-mm", point});
  ASSERT_EQ(alone.exit_status, 0) << alone.err;
  const Struct a = parse(alone.out);
  EXPECT_EQ(field(a, "directions").list_value().values_size(), 1);
  EXPECT_EQ(field(a, "cone_half_angle_deg").number_value(), 0.0);
}

TEST_F(AnalysisCli, DexterityBadInput) {
  expectBad({"dexterity", kPaper}, "--point-mm");
  expectBad({"dexterity", kPaper, "--point-mm", "1,2,inf"}, "--point-mm");
  expectBad({"dexterity", kPaper, "--point-mm", "1,2,3", "--samples", "0"}, "--samples");
}

// ------------------------------------------------------------ report

TEST_F(AnalysisCli, ReportWritesTheFiguresAndTable) {
  const fs::path out = dir_ / "report";
  const ProcessRun r =
      run({"report", "--out", out.string(), "--samples", sanitizerBuild() ? "100" : "500", "--repeats", "1"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  for (const char* svg :
       {"fig3_convergence.svg", "fig4_workspaces.svg", "fig5a_section.svg", "fig5b_dexterity.svg"})
    expectSvg((out / svg).string());
  const std::string table = slurp(out / "table2.md");
  for (const char* row : {"\n| 1 |", "\n| 2 |", "\n| 3 |", "\n| 4 |", "\n| 5 |", "\n| 6 |"})
    EXPECT_NE(table.find(row), std::string::npos) << row << " in\n" << table;
  EXPECT_NE(slurp(out / "README.md").find("cone of half-angle"), std::string::npos);
  expectBad({"report"}, "--out");
}

}  // namespace
