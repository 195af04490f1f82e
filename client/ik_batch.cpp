#include "ik_batch.hpp"

#include <chrono>
#include <stdexcept>
#include <thread>

namespace ccr {

grpc::Status IkBatch::firstError() const {
  for (const grpc::Status& status : statuses)
    if (!status.ok()) return status;
  return grpc::Status::OK;
}

std::pair<size_t, size_t> ikBatchBlock(size_t count, int shards, int b) {
  const size_t n = static_cast<size_t>(shards), block = static_cast<size_t>(b);
  const size_t base = count / n, extra = count % n;
  const size_t first = block * base + std::min(block, extra);
  return {first, first + base + (block < extra ? 1 : 0)};
}

namespace {

/// One block: each IK from the previous converged answer's actuation.
void runBlock(Client& client, const v1::IkRequest& base, const std::vector<IkBatchTarget>& targets,
              size_t first, size_t last, IkBatch* batch) {
  v1::IkRequest request = base;
  for (size_t i = first; i < last; ++i) {
    request.clear_target_position_mm();
    request.clear_target_orientation_wxyz();
    for (double v : targets[i].position_mm) request.add_target_position_mm(v);
    if (targets[i].orientation_wxyz)
      for (double v : *targets[i].orientation_wxyz) request.add_target_orientation_wxyz(v);
    v1::IkResult& result = batch->results[i];
    batch->statuses[i] = client.inverseKinematics(request, &result);
    // The next IK of the block starts where this one ended, if it got there
    // (a failed or unconverged answer is no better start than the last good one).
    if (!batch->statuses[i].ok() || !result.converged()) continue;
    v1::Case& problem = *request.mutable_problem();
    if (!problem.system_id().empty()) {  // a registered system: its actuation list
      *problem.mutable_actuation() = result.actuation();
    } else if (result.actuation_size() == problem.robots_size()) {
      for (int r = 0; r < result.actuation_size(); ++r)
        *problem.mutable_robots(r)->mutable_actuation() = result.actuation(r);
    }
  }
}

}  // namespace

IkBatch solveIkBatch(Client& client, const v1::IkRequest& base, const std::vector<IkBatchTarget>& targets,
                     const IkBatchOptions& options) {
  if (options.shards < 1)
    throw std::invalid_argument("shards: " + std::to_string(options.shards) + " is below 1");
  IkBatch batch;
  batch.results.resize(targets.size());
  batch.statuses.resize(targets.size());
  batch.shards = static_cast<int>(std::min<size_t>(static_cast<size_t>(options.shards), targets.size()));
  const auto start = std::chrono::steady_clock::now();
  // Blocks dealt out over the listed replicas, else left to the channel's balancing.
  const std::vector<std::unique_ptr<Client>> replicas = client.replicaClients();
  std::vector<std::thread> blocks;
  for (int b = 0; b < batch.shards; ++b) {
    const auto [first, last] = ikBatchBlock(targets.size(), batch.shards, b);
    Client& on = replicas.empty() ? client : *replicas[static_cast<size_t>(b) % replicas.size()];
    blocks.emplace_back(runBlock, std::ref(on), std::cref(base), std::cref(targets), first, last, &batch);
  }
  for (std::thread& block : blocks) block.join();
  batch.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  for (size_t i = 0; i < targets.size(); ++i)
    if (batch.statuses[i].ok() && batch.results[i].converged()) ++batch.converged;
  return batch;
}

}  // namespace ccr
