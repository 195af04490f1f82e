// `ccr dds-echo`: prints the bridge's samples, one JSON object per line.
#pragma once

#include "cli_args.hpp"

namespace ccr::cli {

/// --dds-domain N --topic shape|error|status [--count K] [--timeout-s T]:
/// exit 0 when K samples came (or, with no --count, when the timeout
/// passed), 4 when fewer than K came within the timeout.
int runDdsEcho(const CommandLine& line);

}  // namespace ccr::cli
