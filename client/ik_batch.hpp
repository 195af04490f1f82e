// IK along a list of targets (a planned tip trajectory, a grid of points to
// reach) on ccrd, split across the replicas of the client's channel
// (docs/replicas.md). The targets are cut into contiguous blocks, the blocks run at
// once, each on its own chain of calls, dealt out over the replicas of a
// target that lists them (Client::replicaClients), else spread by the
// channel's balancing. Within a block
// every IK starts from the previous converged answer, so each block follows
// its own path through the actuation space, as one client walking the whole
// list would; the first of a block starts from the base request's actuation.
// Results come back in target order.
//
//   ccr::IkBatchOptions options;
//   options.shards = 6;   // e.g. 3 replicas x 2 workers
//   const ccr::IkBatch batch = ccr::solveIkBatch(client, base_request, targets, options);
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "ccr_client.hpp"

namespace ccr {

struct IkBatchTarget {
  std::array<double, 3> position_mm{};                    ///< world frame, mm
  std::optional<std::array<double, 4>> orientation_wxyz;  ///< left out: position only
};

struct IkBatchOptions {
  /// Blocks of targets solved at once; at most one per target. Default 4:
  /// with fewer calls in flight than the replicas' workers some sit idle,
  /// with more each block's path gets shorter (its first IK starts far).
  int shards = 4;
};

struct IkBatch {
  /// One per target, in target order. A call that failed has its status in
  /// `statuses` and an empty result.
  std::vector<v1::IkResult> results;
  std::vector<grpc::Status> statuses;
  int shards = 0;       ///< blocks actually used
  int converged = 0;    ///< results with converged == true
  double time_s = 0.0;  ///< wall time of the whole batch
  /// The first failed call's status, OK if none failed.
  grpc::Status firstError() const;
};

/// Runs `base` (its problem's actuation is the start; its target is
/// replaced) once per target. Throws std::invalid_argument for shards < 1.
IkBatch solveIkBatch(Client& client, const v1::IkRequest& base, const std::vector<IkBatchTarget>& targets,
                     const IkBatchOptions& options = {});

/// Block b of a list of `count` targets cut into `shards` blocks: [first, last).
/// The first count % shards blocks are one longer.
std::pair<size_t, size_t> ikBatchBlock(size_t count, int shards, int b);

}  // namespace ccr
