// The case file and the result document (docs/case-format.md): JSON in the protobuf
// JSON mapping of ccr.v1.Case / ccr.v1.SolveResult (proto/ccr/v1/ccr.proto),
// converted to and from the model's CaseSpec / Solution.
//
// Reading checks the form of the document (JSON syntax, known fields, types,
// vector lengths, finite numbers) and names the offending field; the meaning
// of the case (names resolve, lengths positive, ...) is validateCase's job
// (validate.hpp), which System::build runs.
#pragma once

#include <string>

#include "ccr/case.hpp"
#include "ccr/solver.hpp"

namespace ccr {

namespace v1 {
class Case;
class SolverOptions;
class SolveResult;
}  // namespace v1

/// Parses a case document. Throws InvalidInput whose path names the field
/// (e.g. "robots[1].base.position_mm") or, for malformed JSON, whose reason
/// gives the line and column; the message is always one line. Fields left
/// out take the contract's defaults (identity orientation, zero vectors,
/// WORLD frame, WELD kind, SolveOptions' defaults).
CaseSpec parseCaseJson(const std::string& text);

/// Reads and parses a case file; an unreadable file is an InvalidInput
/// naming the path.
CaseSpec loadCaseFile(const std::string& path);

/// The case as a document that parseCaseJson reads back to an equal CaseSpec
/// (every solver option written out explicitly).
std::string caseToJson(const CaseSpec& spec, bool pretty = false);

/// The result document of a solve: proto field names, every scalar printed
/// (so "converged": false appears); branch_ambiguous and ambiguous_at_t only
/// when the path was ambiguous.
std::string solutionToJson(const Solution& solution, bool pretty = false);

// The same conversions on the ccr.v1 messages themselves (the gRPC service
// and its clients). The JSON functions above are these plus the JSON mapping.

/// A case message (from a JSON document or off the wire) as a CaseSpec:
/// checks vector lengths and finite numbers and names the field like
/// parseCaseJson does. A message naming a system_id, or carrying the
/// top-level actuation that goes with one, is refused: only ccrd resolves
/// registered systems.
CaseSpec caseFromProto(const v1::Case& message);

/// The solver options of a message (path "solver..." in errors); fields left
/// out keep SolveOptions' defaults.
SolveOptions solverOptionsFromProto(const v1::SolverOptions& message);

/// Parses a case document into its message without converting it (what a
/// ccrd client sends); the same errors as parseCaseJson for the form of the
/// document (syntax, unknown fields, types, non-finite numbers).
v1::Case caseMessageFromJson(const std::string& text);

/// The case as a message (every solver option written out explicitly).
v1::Case caseToProto(const CaseSpec& spec);

/// The result message of a solve; solutionToJson prints exactly this.
v1::SolveResult solutionToProto(const Solution& solution);

/// A result message as solutionToJson prints it.
std::string solveResultToJson(const v1::SolveResult& result, bool pretty = false);

}  // namespace ccr
