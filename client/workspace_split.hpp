// A Workspace call split across the replicas of the client's channel
// (docs/replicas.md): the sampling is cut into contiguous parts (WorkspaceRequest's
// first_sample / sample_count), the parts run at once, dealt out over the
// replicas of a target that lists them (Client::replicaClients), else spread
// by the channel's balancing, and their results are merged in sampling order. Every sample is the cold solve
// at its actuation, which depends on no other sample, so the merged result
// is the unsplit call's bit for bit (tips, unanswered samples, bounds, hull
// volume), apart from the wall time.
#pragma once

#include "ccr_client.hpp"

namespace ccr {

struct WorkspaceSplit {
  int parts = 0;        ///< parts actually used (at most one per sample)
  double time_s = 0.0;  ///< wall time of the whole call
};

/// Runs `request` (answer cold; samples 0 means the server's default of
/// 1000) in `parts` parts and merges them into *result. The first failed
/// part's status if one fails. Throws std::invalid_argument for parts < 1 or
/// a request that is itself a part or asks for follow-path answers.
grpc::Status workspaceSplit(Client& client, const v1::WorkspaceRequest& request, int parts,
                            v1::WorkspaceResult* result, WorkspaceSplit* split = nullptr);

}  // namespace ccr
