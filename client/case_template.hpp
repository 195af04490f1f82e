// `ccr template`: a starting case a lab edits into its own (1, 2 or N
// catheters, a coupling kind, optionally an object held by every tip). The
// case is valid and solves as written, so an edit that breaks it is the
// edit's fault; what each field means is in docs/case-format.md.
#pragma once

#include <string>

#include "ccr/case.hpp"

namespace ccr::cli {

struct TemplateOptions {
  int robots = 2;                           ///< catheters, [1, 8]
  CouplingKind kind = CouplingKind::kWeld;  ///< how the catheters are joined
  bool object = false;  ///< the tips hold one object (else: tips welded to the first's shaft)
};

/// The case: SteeroCath-T-like catheters (the paper's tubes) whose bases
/// stand on a circle around the first one, inserted along world +z.
CaseSpec templateCase(const TemplateOptions& options);

/// One line per field the user is expected to change, each starting with
/// "# ", for a terminal next to the JSON (JSON itself has no comments).
std::string templateNotes(const TemplateOptions& options);

}  // namespace ccr::cli
