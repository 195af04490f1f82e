// `ccr record`: a recording (docs/calibration-live.md) straight from DDS, no
// ccrd needed: the drivers' ActuatorState and the trackers' TrackerPose,
// each tracker sample paired with every robot's actuation at its time.
#pragma once

#include "cli_args.hpp"

namespace ccr::cli {

int runRecord(const CommandLine& line);

}  // namespace ccr::cli
