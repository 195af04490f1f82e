// ccr_consumer CASE.json [TIPS.txt]: solves the case through an installed
// libccr and prints the contract's result JSON, as `ccr solve` does. With
// TIPS.txt it also writes each robot's tip as the consumer itself reads it
// from the Solution (name, position, orientation w x y z), so that a struct
// the consumer lays out otherwise than the library shows as wrong numbers.
#include <cstdio>
#include <iostream>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"

int main(int argc, char** argv) {
  if (argc != 2 && argc != 3) {
    std::cerr << "usage: ccr_consumer CASE.json [TIPS.txt]\n";
    return 2;
  }
  const ccr::CaseSpec spec = ccr::loadCaseFile(argv[1]);
  const ccr::Solution solution = ccr::solveCase(spec);
  std::cout << ccr::solutionToJson(solution) << "\n";
  if (argc == 3) {
    std::FILE* tips = std::fopen(argv[2], "w");
    if (!tips) {
      std::cerr << "cannot write " << argv[2] << "\n";
      return 2;
    }
    for (const ccr::RobotResult& robot : solution.robots) {
      const ccr::PoseResult& tip = robot.tip;
      std::fprintf(tips, "%s %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", robot.name.c_str(),
                   tip.position_mm.x(), tip.position_mm.y(), tip.position_mm.z(), tip.orientation.w(),
                   tip.orientation.x(), tip.orientation.y(), tip.orientation.z());
    }
    std::fclose(tips);
  }
  return solution.summary.converged ? 0 : 3;
}
