// The `ccr` command line as a process (docs/cli.md):
// exit status, stdout and stderr of the real binary.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

extern char** environ;

namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_status = -1;  ///< -1 if the process did not exit normally
  std::string out;
  std::string err;
};

std::string readFile(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

void writeFile(const fs::path& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary);
  file << text;
}

size_t count(const std::string& text, const std::string& part) {
  size_t n = 0;
  for (size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + part.size())) ++n;
  return n;
}

/// The paper's cooperative case (tests/data/paper-supportive.json), one
/// object per line so that the bad-input tests can edit single fields.
const char* const kPaperCase = R"({
  "robots": [
    {"name": "operative", "base": {"position_mm": [0, 0, 0]},
     "segments": [
       {"name": "proximal", "length_mm": 1000, "ei1_nmm2": 620, "ei2_nmm2": 810, "gj_nmm2": 540},
       {"name": "distal", "length_mm": 77, "ei1_nmm2": 190, "ei2_nmm2": 420, "gj_nmm2": 230, "steerable": true},
       {"name": "tip", "length_mm": 20, "ei1_nmm2": 1850, "ei2_nmm2": 2420, "gj_nmm2": 1160}],
     "actuation": {"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0.02}},
    {"name": "supportive", "base": {"position_mm": [40, 0, 0]},
     "segments": [
       {"name": "proximal", "length_mm": 1000, "ei1_nmm2": 620, "ei2_nmm2": 810, "gj_nmm2": 540},
       {"name": "distal", "length_mm": 77, "ei1_nmm2": 190, "ei2_nmm2": 420, "gj_nmm2": 230, "steerable": true},
       {"name": "tip", "length_mm": 20, "ei1_nmm2": 1850, "ei2_nmm2": 2420, "gj_nmm2": 1160}],
     "actuation": {"insertion_mm": 40, "rotation_rad": 0, "curvature_per_mm": -0.02}}
  ],
  "couplings": [
    {"kind": "WELD", "a": {"robot": "operative", "segment_end": "proximal"},
     "b": {"robot": "supportive", "segment_end": "tip"}, "offset_mm": [2.4, 0, 0]}
  ]
})";

/// kPaperCase with the n-th (0-based) occurrence of `from` replaced.
std::string paperWith(const std::string& from, const std::string& to, int occurrence = 0) {
  std::string text = kPaperCase;
  size_t at = text.find(from);
  for (int i = 0; i < occurrence && at != std::string::npos; ++i) at = text.find(from, at + 1);
  EXPECT_NE(at, std::string::npos) << "kPaperCase has no " << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string pattern = (fs::temp_directory_path() / "ccr_cli_test_XXXXXX").string();
    ASSERT_NE(mkdtemp(pattern.data()), nullptr);
    dir_ = pattern;
  }
  void TearDown() override {
    std::error_code ignored;
    fs::remove_all(dir_, ignored);
  }

  /// Writes `text` as a case file in the test's directory; returns its path.
  std::string writeCase(const std::string& text, const std::string& name = "case.json") {
    const fs::path path = dir_ / name;
    writeFile(path, text);
    return path.string();
  }

  /// Runs the ccr binary with `args`, stdin from /dev/null.
  CliRun run(const std::vector<std::string>& args) {
    const fs::path out_path = dir_ / "stdout", err_path = dir_ / "stderr";
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> argv_text = {CCR_CLI};
    argv_text.insert(argv_text.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : argv_text) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_t pid = 0;
    const int spawned = posix_spawn(&pid, CCR_CLI, &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    CliRun result;
    EXPECT_EQ(spawned, 0) << "cannot start " << CCR_CLI;
    if (spawned != 0) return result;
    int status = 0;
    EXPECT_EQ(waitpid(pid, &status, 0), pid);
    result.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    result.out = readFile(out_path);
    result.err = readFile(err_path);
    return result;
  }

  /// `ccr solve` on `case_text` must fail as bad input: exit 2, nothing on
  /// stdout, exactly one stderr line that contains `field`.
  void expectBadInput(const std::string& case_text, const std::string& field,
                      const std::vector<std::string>& extra_args = {}) {
    std::vector<std::string> args = {"solve", writeCase(case_text)};
    args.insert(args.end(), extra_args.begin(), extra_args.end());
    expectBadInvocation(args, field);
  }

  void expectBadInvocation(const std::vector<std::string>& args, const std::string& field) {
    const CliRun r = run(args);
    EXPECT_EQ(r.exit_status, 2) << r.err;
    EXPECT_EQ(r.out, "");
    EXPECT_EQ(count(r.err, "\n"), 1u) << "stderr: " << r.err;
    EXPECT_EQ(r.err.back(), '\n');
    EXPECT_NE(r.err.find(field), std::string::npos) << "stderr does not name " << field << ": " << r.err;
  }

  fs::path dir_;
};

// --- bad input: exit 2, one line naming the field --------------------------

TEST_F(CliTest, NonFiniteNumbersInAnySpelling) {
  expectBadInput(paperWith(R"("insertion_mm": 40)", R"("insertion_mm": NaN)"),
                 "robots[1].actuation.insertion_mm");
  expectBadInput(paperWith(R"("length_mm": 77)", R"("length_mm": Infinity)"),
                 "robots[0].segments[1].length_mm");
  expectBadInput(paperWith(R"("gj_nmm2": 230)", R"("gj_nmm2": -Infinity)", 1),
                 "robots[1].segments[1].gj_nmm2");
  expectBadInput(paperWith(R"("curvature_per_mm": 0.02)", R"("curvature_per_mm": 1e999)"),
                 "robots[0].actuation.curvature_per_mm");
  expectBadInput(paperWith(R"("offset_mm": [2.4, 0, 0])", R"("offset_mm": [2.4, "NaN", 0])"),
                 "couplings[0].offset_mm[1]");
}

TEST_F(CliTest, NegativeLengthAndZeroStiffness) {
  expectBadInput(paperWith(R"("length_mm": 77)", R"("length_mm": -77)"), "robots[0].segments[1].length_mm");
  expectBadInput(paperWith(R"("ei1_nmm2": 620)", R"("ei1_nmm2": 0)", 1), "robots[1].segments[0].ei1_nmm2");
  expectBadInput(paperWith(R"("gj_nmm2": 1160)", R"("gj_nmm2": 0)"), "robots[0].segments[2].gj_nmm2");
}

TEST_F(CliTest, InsertionOutsideItsRange) {
  const std::string below = writeCase(paperWith(R"("insertion_mm": 40)", R"("insertion_mm": -5)"));
  const CliRun r = run({"solve", below});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_EQ(r.err, "robots[1].actuation.insertion_mm: -5 is below 0\n");  // the contract's example
  EXPECT_EQ(r.out, "");
  expectBadInput(paperWith(R"("insertion_mm": 40)", R"("insertion_mm": 1200)"),
                 "robots[1].actuation.insertion_mm: 1200 is above the first segment's length 1000");
}

TEST_F(CliTest, UnknownRobotSegmentObject) {
  expectBadInput(paperWith(R"("robot": "supportive")", R"("robot": "x")"),
                 "couplings[0].b.robot: unknown robot \"x\"");
  expectBadInput(paperWith(R"("segment_end": "proximal")", R"("segment_end": "middle")"),
                 "couplings[0].a.segment_end");
  expectBadInput(
      paperWith(R"("a": {"robot": "operative", "segment_end": "proximal"})", R"("a": {"object": "probe"})"),
      "couplings[0].a.object: unknown object \"probe\"");
}

TEST_F(CliTest, DuplicateNames) {
  expectBadInput(paperWith(R"("name": "supportive")", R"("name": "operative")"), "robots[1].name");
  expectBadInput(paperWith(R"("name": "tip")", R"("name": "distal")"), "robots[0].segments[2].name");
  expectBadInput(
      paperWith(R"("couplings": [)", R"("objects": [{"name": "probe"}, {"name": "probe"}], "couplings": [)"),
      "objects[1].name");
}

TEST_F(CliTest, DuplicateKeysAndQuotedNumbers) {
  expectBadInput(paperWith(R"("insertion_mm": 100)", R"("insertion_mm": 100, "insertion_mm": 90)"),
                 "robots[0].actuation.insertion_mm: duplicate key");
  expectBadInput(paperWith(R"("insertion_mm": 100)", R"("insertion_mm": "0x5a")"),
                 "robots[0].actuation.insertion_mm: \"0x5a\" is a string");
}

TEST_F(CliTest, ZeroQuaternion) {
  expectBadInput(paperWith(R"("position_mm": [40, 0, 0])",
                           R"("position_mm": [40, 0, 0], "orientation_wxyz": [0, 0, 0, 0])"),
                 "robots[1].base.orientation_wxyz");
  expectBadInput(paperWith(R"("offset_mm": [2.4, 0, 0])",
                           R"("offset_mm": [2.4, 0, 0], "relative_orientation_wxyz": [0, 0, 0, 0])"),
                 "couplings[0].relative_orientation_wxyz");
}

TEST_F(CliTest, WrongVectorLength) {
  expectBadInput(paperWith(R"("position_mm": [40, 0, 0])", R"("position_mm": [40, 0])"),
                 "robots[1].base.position_mm");
}

TEST_F(CliTest, MalformedJsonAndUnknownFields) {
  std::string truncated = kPaperCase;
  truncated.resize(truncated.size() / 2);
  expectBadInput(truncated, "invalid JSON at line");
  expectBadInput(paperWith(R"("rotation_rad": 0,)", R"("rotation_rad": 0)"), "invalid JSON at line 8");
  expectBadInput("", "invalid JSON at line 1, column 1");
  expectBadInput(paperWith(R"("kind": "WELD")", R"("kind": "WELD", "stiffness": 3)"),
                 "couplings[0].stiffness");
  expectBadInput(paperWith(R"("kind": "WELD")", R"("kind": "GLUE")"), "couplings[0].kind");
}

TEST_F(CliTest, SelfCouplingAndObjectHeldByNothing) {
  expectBadInput(paperWith(R"("b": {"robot": "supportive", "segment_end": "tip"})",
                           R"("b": {"robot": "operative", "segment_end": "proximal"})"),
                 "couplings[0]: joins a point to itself");
  expectBadInput(paperWith(R"("couplings": [)", R"("objects": [{"name": "probe"}], "couplings": [)"),
                 "objects[0]: object \"probe\" is held by no coupling");
}

TEST_F(CliTest, BadOptionsCommandsAndFiles) {
  const std::string paper = writeCase(kPaperCase);
  expectBadInvocation({"solve", paper, "--shape-points", "-3"}, "--shape-points");
  expectBadInvocation({"solve", paper, "--shape-points", "ten"}, "--shape-points");
  expectBadInvocation({"solve", paper, "--frobnicate", "1"}, "--frobnicate");
  expectBadInvocation({"solve"}, "CASE.json");
  expectBadInvocation({"solve", (dir_ / "missing.json").string()}, "missing.json");
  expectBadInvocation({"frobnicate", paper}, "unknown command");
  expectBadInvocation({}, "command");
  // --server works now (remote mode, tests/integration/server_test.cpp); an
  // empty address is still bad usage.
  expectBadInvocation({"--server", "", "solve", paper}, "--server");
  expectBadInvocation({"--server", "127.0.0.1:50051", "frobnicate", paper}, "unknown command");
  expectBadInvocation({"bench", paper, "--repeats", "0"}, "--repeats");
}

TEST_F(CliTest, TheCasesOwnShapePointsIsCheckedBeforeTheFlagReplacesIt) {
  for (const char* bad : {"-1", "10001"}) {
    const std::string text =
        paperWith(R"("couplings": [)", std::string(R"("shape_points": )") + bad + R"(, "couplings": [)");
    expectBadInput(text, "shape_points: " + std::string(bad) + " is outside [0, 10000]");
    expectBadInput(text, "shape_points: " + std::string(bad) + " is outside [0, 10000]",
                   {"--shape-points", "5"});
  }
  // A valid value in the case is still replaced by the flag.
  const CliRun r =
      run({"solve", writeCase(paperWith(R"("couplings": [)", R"("shape_points": 3, "couplings": [)")),
           "--shape-points", "5"});
  EXPECT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(count(r.out, "\"s_mm\""), 10u) << "5 samples for each of the 2 robots";
}

TEST_F(CliTest, AKnobOnARobotWithoutASteerableSegmentIsBadInput) {
  // The knob bends the steerable segment only: on a robot without one a
  // non-zero knob would change nothing, so the case is refused.
  const std::string no_steerable =
      paperWith(R"("gj_nmm2": 230, "steerable": true})", R"("gj_nmm2": 230})", 1);
  expectBadInput(no_steerable, "robots[1].actuation.curvature_per_mm: -0.02 is not 0");
  // A zero knob there is fine.
  const CliRun r =
      run({"solve", writeCase(paperWith(R"("curvature_per_mm": -0.02)", R"("curvature_per_mm": 0)")),
           "--shape-points", "0"});
  EXPECT_NE(r.exit_status, 2) << r.err;
}

TEST_F(CliTest, SolvePrintsShapeSamplesByDefault) {
  // The case leaves shape_points at 0: `ccr solve` prints 50 samples a robot,
  // --shape-points 0 the tips only, and the answer is the same either way.
  const CliRun samples = run({"solve", writeCase(kPaperCase)});
  const CliRun tips = run({"solve", writeCase(kPaperCase), "--shape-points", "0"});
  ASSERT_EQ(samples.exit_status, 0) << samples.err;
  ASSERT_EQ(tips.exit_status, 0) << tips.err;
  EXPECT_EQ(count(samples.out, "\"s_mm\""), 100u) << "50 samples for each of the 2 robots";
  EXPECT_EQ(count(tips.out, "\"s_mm\""), 0u);
  EXPECT_EQ(count(tips.out, "\"shape\":[]"), 2u) << tips.out.substr(0, 400);
  // Everything but the samples and the wall time is the same text in both.
  const auto comparable = [](std::string out) {
    for (size_t at = out.find("\"shape\":["); at != std::string::npos; at = out.find("\"shape\":[", at + 1)) {
      size_t end = at + 8, depth = 0;  // at the opening bracket
      for (; end < out.size(); ++end) {
        if (out[end] == '[') ++depth;
        if (out[end] == ']' && --depth == 0) break;
      }
      out.erase(at, end + 1 - at);
    }
    const size_t time = out.find("\"solve_time_us\":");
    if (time != std::string::npos) out.erase(time, out.find_first_of(",}", time) - time);
    return out;
  };
  EXPECT_EQ(comparable(samples.out), comparable(tips.out));
}

TEST_F(CliTest, EveryCommandPrintsItsOwnHelp) {
  for (const char* command :
       {"solve", "template", "bench", "jacobian", "ik", "workspace", "dexterity", "report", "dds-echo"}) {
    const CliRun r = run({command, "--help"});
    EXPECT_EQ(r.exit_status, 0) << command << ": " << r.err;
    EXPECT_NE(r.out.find(std::string("  ") + command + " "), std::string::npos) << command << ": " << r.out;
    // Its own usage, not the whole list: no other command's synopsis.
    const char* other = std::string(command) == "solve" ? "  bench CASE.json" : "  solve CASE.json";
    EXPECT_EQ(r.out.find(other), std::string::npos) << command << " printed the whole usage: " << r.out;
    EXPECT_EQ(r.err, "");
  }
  const CliRun help = run({"help", "ik"});
  EXPECT_EQ(help.exit_status, 0);
  EXPECT_NE(help.out.find("--target-position-mm"), std::string::npos) << help.out;
}

TEST_F(CliTest, TemplatesSolveAsPrinted) {
  for (const std::vector<std::string>& options : {std::vector<std::string>{},
                                                  {"--robots", "1"},
                                                  {"--robots", "3", "--coupling", "axial-revolute"},
                                                  {"--robots", "2", "--coupling", "spherical"},
                                                  {"--robots", "3", "--object"}}) {
    std::vector<std::string> args = {"template"};
    args.insert(args.end(), options.begin(), options.end());
    const CliRun made = run(args);
    ASSERT_EQ(made.exit_status, 0) << made.err;
    EXPECT_NE(made.err.find("docs/case-format.md"), std::string::npos) << made.err;
    const CliRun solved = run({"solve", writeCase(made.out), "--shape-points", "0"});
    // A starting point a user edits should be a clean one: not on a fold or a
    // bifurcation, where the answer depends on how the path crossed it.
    EXPECT_EQ(solved.out.find("\"branch_ambiguous\":true"), std::string::npos)
        << "template " << (options.empty() ? "" : options[1]) << " is flagged: " << solved.out.substr(0, 300);
    EXPECT_EQ(solved.exit_status, 0) << "template " << (options.empty() ? "" : options[0]) << ": "
                                     << solved.err << solved.out.substr(0, 300);
  }
  expectBadInvocation({"template", "--robots", "9"}, "--robots");
  expectBadInvocation({"template", "--robots", "1", "--coupling", "weld"}, "--coupling");
  expectBadInvocation({"template", "--coupling", "glue"}, "--coupling");
}

TEST_F(CliTest, HelpGoesToStdout) {
  const CliRun r = run({"--help"});
  EXPECT_EQ(r.exit_status, 0);
  EXPECT_NE(r.out.find("solve CASE.json"), std::string::npos) << r.out;
  EXPECT_EQ(r.err, "");
}

// --- solving: exit 0 converged, 3 not converged ----------------------------

TEST_F(CliTest, PaperCaseConverges) {
  const CliRun r =
      run({"solve", std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json", "--shape-points", "5"});
  EXPECT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(r.err, "");
  EXPECT_NE(r.out.find("\"converged\":true"), std::string::npos) << r.out.substr(0, 300);
  EXPECT_NE(r.out.find("\"name\":\"operative\""), std::string::npos);
  EXPECT_EQ(count(r.out, "\"s_mm\""), 10u) << "5 samples for each of the 2 robots";
  EXPECT_EQ(count(r.out, "\n"), 1u) << "one JSON line";
}

TEST_F(CliTest, NotConvergedPrintsTheResultAndExits3) {
  // One LM iteration from a wrench guess far from equilibrium cannot converge.
  const std::string text = paperWith("\n  ]\n}", R"(],
  "solver": {"max_iterations": 1,
             "initial_wrench": [{"force_n": [3, -2, 5], "moment_nmm": [400, -300, 200]}]}
})");
  const CliRun r = run({"solve", writeCase(text)});
  EXPECT_EQ(r.exit_status, 3) << r.err;
  EXPECT_NE(r.out.find("\"converged\":false"), std::string::npos) << r.out.substr(0, 300);
  EXPECT_NE(r.out.find("\"termination\""), std::string::npos);
  EXPECT_EQ(r.err, "");
}

TEST_F(CliTest, BenchPrintsTheContractKeys) {
  const CliRun r =
      run({"bench", std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json", "--repeats", "1"});
  EXPECT_EQ(r.exit_status, 0) << r.err;
  for (const char* key : {"\"cold_us\": {\"median\": ", "\"p90\": ", "\"warm_us\": {", "\"jacobian_us\": ",
                          "\"iterations_cold\": ", "\"sweeps_cold\": ", "\"unscaled\": {"})
    EXPECT_NE(r.out.find(key), std::string::npos) << key << " missing in " << r.out;
}

}  // namespace
