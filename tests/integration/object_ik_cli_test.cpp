// `ccr ik CASE --target-object NAME` (docs/cli.md): the peer's continuum
// Stewart-Gough IK problem through the command line, and its bad input.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"

namespace ccr {
namespace object_ik_cli_test {

namespace fs = std::filesystem;

struct CcrRun {
  int exit_status = -1;
  std::string out, err;
};

std::string readAll(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

/// Runs the ccr binary with `args` (no shell quoting needed: plain words).
CcrRun runCcr(const fs::path& dir, const std::vector<std::string>& args) {
  std::string command = CCR_CLI;
  for (const std::string& a : args) command += " " + a;
  command += " >" + (dir / "out").string() + " 2>" + (dir / "err").string() + " </dev/null";
  const int status = std::system(command.c_str());
  CcrRun r;
  r.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = readAll(dir / "out");
  r.err = readAll(dir / "err");
  return r;
}

class ObjectIkCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("ccr-object-ik-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // The peer's platform with every leg at 480 mm: IK must find its lengths.
    CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/peer-stewart-gough.json");
    for (RobotSpec& robot : spec.robots) robot.actuation.insertion_mm = 480.0;
    case_path_ = (dir_ / "platform.json").string();
    std::ofstream(case_path_) << caseToJson(spec);
  }
  void TearDown() override {
    std::error_code ignored;
    fs::remove_all(dir_, ignored);
  }
  fs::path dir_;
  std::string case_path_;
};

TEST_F(ObjectIkCli, FindsThePeersLegLengths) {
  // Default tolerance 1e-4 mm; the peer's code run tightly (residual norm 2.3e-13): its Cosserat legs.
  const double peer_mm[6] = {482.314669008307, 487.571084140665, 484.905823497979,
                             482.314669008301, 487.571084140677, 484.905823497966};
  const CcrRun r = runCcr(dir_, {"ik", case_path_, "--target-object", "platform", "--target-position-mm",
                                 "0,20,480", "--target-orientation-wxyz", "1,0,0,0"});
  ASSERT_EQ(r.exit_status, 0) << r.err << r.out;
  EXPECT_NE(r.out.find("\"converged\": true"), std::string::npos) << r.out;
  const std::regex insertion(R"re("insertion_mm": ([-0-9.eE+]+))re");
  std::vector<double> lengths;
  for (auto it = std::sregex_iterator(r.out.begin(), r.out.end(), insertion); it != std::sregex_iterator();
       ++it)
    lengths.push_back(std::stod((*it)[1].str()));
  ASSERT_EQ(lengths.size(), 6u) << r.out;
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(lengths[i], peer_mm[i], 1e-3) << "leg " << i;
}

TEST_F(ObjectIkCli, UnknownObjectIsBadInput) {
  const CcrRun r =
      runCcr(dir_, {"ik", case_path_, "--target-object", "lid", "--target-position-mm", "0,20,480"});
  EXPECT_EQ(r.exit_status, 2) << r.err;
  EXPECT_EQ(r.out, "");
  EXPECT_NE(r.err.find("--target-object"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  // An option of the tip IK that the object IK does not take.
  const CcrRun tip = runCcr(dir_, {"ik", case_path_, "--target-object", "platform", "--target-position-mm",
                                   "0,20,480", "--tip", "leg0"});
  EXPECT_EQ(tip.exit_status, 2) << tip.err;
  EXPECT_NE(tip.err.find("--tip"), std::string::npos) << tip.err;
}

}  // namespace object_ik_cli_test
}  // namespace ccr
