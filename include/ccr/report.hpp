// The paper's figures and table, regenerated from scratch (analysis issue,
// `ccr report`): Fig. 3 (SND vs. unscaled Levenberg-Marquardt from six
// initial guesses: residual against iteration), Fig. 4 (workspaces of one
// catheter and of the CCR), Fig. 5 (mid-plane section of both; tip
// orientations at one point) and Table II (iterations, sweeps and time of
// both formulations), so that anyone can set them beside the paper's.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "ccr/case.hpp"

namespace ccr {

/// The paper's case study (tests/data/paper-supportive.json):
/// two SteeroCath-T catheters 40 mm apart, the supportive tip welded to the
/// end of the operative's proximal shaft.
CaseSpec paperCase();

/// The actuation limits the report samples within when the case gives none
/// for the first two robots: insertions and knobs of the paper's planar
/// study around its nominal actuation (ranges stated in the report's README).
CaseSpec withReportLimits(CaseSpec spec);

struct ReportOptions {
  long long workspace_samples = 6000;  ///< per workspace
  long long dexterity_samples = 60;
  int convergence_iterations = 40;  ///< Fig. 3: residual after k = 0..this many LM iterations
  int timing_repeats = 15;          ///< Table II: median of this many timed solves
  std::function<void(const std::string&)> progress;  ///< stage names, for a terminal
};

struct ReportResult {
  std::vector<std::string> files;  ///< paths written
  std::string table_markdown;      ///< Table II
};

/// Writes fig3_convergence.svg, fig4_workspaces.svg, fig5a_section.svg,
/// fig5b_dexterity.svg, table2.md and README.md into out_dir (which must
/// exist). Throws InvalidInput for a case it cannot use (fewer than two robots
/// or no coupling: Fig. 3 and Table II are about the coupled solve) and
/// std::runtime_error if a file cannot be written.
ReportResult writeReport(const CaseSpec& spec, const std::string& out_dir, const ReportOptions& options);

}  // namespace ccr
