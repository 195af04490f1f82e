// `ccr dds-echo`: prints the bridge's samples, one JSON object per line.
#pragma once

#include "cli_args.hpp"

namespace ccr::cli {

/// --dds-domain N --topic shape|error|status [--count K] [--timeout-s T]:
/// the bridge's own topics; --topic tf|tf_static|markers|tip_pose [--system S]
/// or --topic path --robot R [--system S]: the ROS 2 ones (S default "default"),
/// in their ROS units.
/// exit 0 when K samples came (or, with no --count, when the timeout
/// passed), 4 when fewer than K came within the timeout.
int runDdsEcho(const CommandLine& line);

}  // namespace ccr::cli
