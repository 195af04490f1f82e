// `ccr --server HOST:PORT <command> ...`: the command line's commands run by
// a ccrd instead of in-process, printing the same JSON with the same exit
// status (0 converged, 3 not converged, 2 bad input naming the field, 1 the
// server could not be reached or failed). Plus `health [SERVICE]`,
// `systems` and `register ID CASE.json`, which exist only against a server.
#pragma once

namespace ccr::cli {

/// Runs the whole command line (argv holds --server somewhere); returns the
/// exit status. Prints errors itself (one line on stderr).
int runRemote(int argc, char** argv);

/// The help text of the remote mode.
extern const char* const kRemoteUsage;

}  // namespace ccr::cli
