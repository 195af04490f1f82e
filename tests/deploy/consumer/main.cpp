// ccr_consumer CASE.json: solves the case through an installed libccr and
// prints the contract's result JSON, as `ccr solve` does.
#include <iostream>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: ccr_consumer CASE.json\n";
    return 2;
  }
  const ccr::CaseSpec spec = ccr::loadCaseFile(argv[1]);
  const ccr::Solution solution = ccr::solveCase(spec);
  std::cout << ccr::solutionToJson(solution) << "\n";
  return solution.summary.converged ? 0 : 3;
}
