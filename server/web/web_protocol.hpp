// The JSON messages of ccrd's web view (docs/live.md) over its WebSocket, /ws.
// Server to page: "hello" (the systems, their limits and geometry), "live"
// (the DDS bridge's newest shapes, tracker poses, model errors and states,
// each with the registered system version it was solved or compared with,
// at most WebOptions::live_rate_hz, 30 Hz), "solution" (the answer to a slider's "solve"),
// "superseded" (a solve dropped for a newer one of the same page) and
// "error" (a bad message: which field, why; nothing changed). Page to
// server: only {"type": "solve", ...}. Units in every name, as everywhere
// in ccr: mm, rad, 1/mm, ns, us.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "ccr/actuation.hpp"
#include "ccr/solver.hpp"
#include "engine/systems.hpp"

namespace ccr::server::web {

/// A bad message from a page: the field (a JSON path, "" for the whole
/// message) and what is wrong with it.
struct BadMessage : std::runtime_error {
  BadMessage(std::string field_path, const std::string& reason)
      : std::runtime_error(field_path.empty() ? reason : field_path + ": " + reason),
        field(std::move(field_path)) {}
  std::string field;
};

/// {"type": "solve", "id": 7, "system": "default", "shape_points": 50,
///  "actuation": [{"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0.02}, ...]}
/// id: optional integer 0..2^53 echoed in the answer; system: optional,
/// "default" if left out; shape_points: optional, 2..max (default 50);
/// actuation: every robot of the system, in its order, all three inputs.
struct SolveRequest {
  std::optional<int64_t> id;
  std::string system = "default";
  int shape_points = 50;
  std::vector<Actuation> actuation;
};

/// Parses and checks the form of a page's message (JSON syntax, types,
/// unknown or missing fields). Limits are the engine's to check
/// (resolveProblem). Throws BadMessage. `id_out` gets the message's id as
/// soon as it is known, so that an error can name it.
SolveRequest parseSolveRequest(const std::string& text, std::optional<int64_t>* id_out);

std::string jsonString(const std::string& text);
/// %.17g (round trip); null for a non-finite number.
std::string jsonNumber(double value);

std::string errorMessage(const std::optional<int64_t>& id, const std::string& field, const std::string& text);
std::string supersededMessage(const std::optional<int64_t>& id);
/// The systems a page may solve (the registry's), with limits and geometry.
std::string helloMessage(const std::vector<std::shared_ptr<const SystemEntry>>& systems, bool live,
                         double live_rate_hz);
/// The answer of a "solve": `result_json` is `ccr solve`'s own document
/// (solutionToJson) of that actuation.
std::string solutionMessage(const SolveRequest& request, const std::string& result_json, bool warm_started,
                            double server_time_us);

}  // namespace ccr::server::web
