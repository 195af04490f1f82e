// ccrd's configuration: defaults, then the JSON config file, then the flags
// (each later source overrides the earlier). One message (config.proto)
// holds it all, so a flag and a config-file field are the same thing.
#pragma once

#include <stdexcept>
#include <string>

#include "config.pb.h"

namespace ccr::server {

/// A bad flag, config file or value; the message is one line naming it.
struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Every field set to its default.
ccrd::Config defaultConfig();

/// Defaults, then --config FILE (if given), then the other flags. Throws
/// ConfigError. Sets *help when --help / -h was given (nothing else parsed).
ccrd::Config parseCommandLine(int argc, const char* const* argv, bool* help);

/// Checks ranges and combinations (a key without a cert, ...); throws ConfigError.
void checkConfig(const ccrd::Config& config);

/// The --help text: every flag, its default and what it does.
std::string helpText();

/// HOST:PORT with a non-empty host and a port in 1..65535 (an IPv6 host in
/// brackets, [::1]:18944); false when it is not one.
bool splitHostPort(const std::string& address, std::string* host, int* port);

/// The resolved worker count (0 means one per core).
int workerCount(const ccrd::Config& config);

}  // namespace ccr::server
