// The assembly path the equilibrium study (study/path_study.cpp) and the test that pins its
// draws both take as the reference: 512 equal steps on the full grid, each
// corrected to 1e-8. One definition, so that the study and the pinned test
// compare against the same path.
#pragma once

#include "ccr/options.hpp"

namespace ccr {

inline SolveOptions referencePathOptions(SolveOptions options) {
  options.path_step_coarsening = 1.0;
  options.initial_path_step = options.max_path_step = 1.0 / 512.0;
  options.path_tolerance = 1e-8;
  options.max_continuation_steps = 5000;
  return options;
}

}  // namespace ccr
