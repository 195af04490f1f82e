#include "workspace_split.hpp"

#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include "ccr/reachable_set.hpp"
#include "ik_batch.hpp"

namespace ccr {

grpc::Status workspaceSplit(Client& client, const v1::WorkspaceRequest& request, int parts,
                            v1::WorkspaceResult* result, WorkspaceSplit* split) {
  if (parts < 1) throw std::invalid_argument("parts: " + std::to_string(parts) + " is below 1");
  if (request.first_sample() != 0 || request.sample_count() != 0)
    throw std::invalid_argument("the request is already a part (first_sample / sample_count)");
  if (!request.answer().empty() && request.answer() != "cold")
    throw std::invalid_argument(
        "a split sampling needs the cold answer (follow-path samples depend on the "
        "ones before)");
  const long long samples = request.samples() == 0 ? 1000 : request.samples();
  const int used = static_cast<int>(std::min<long long>(parts, std::max<long long>(samples, 1)));
  std::vector<v1::WorkspaceResult> results(static_cast<size_t>(used));
  std::vector<grpc::Status> statuses(static_cast<size_t>(used));
  const auto start = std::chrono::steady_clock::now();
  const std::vector<std::unique_ptr<Client>> replicas = client.replicaClients();
  std::vector<std::thread> threads;
  for (int p = 0; p < used; ++p) {
    // Contiguous parts, the first samples % parts one longer (as IK batches).
    const auto [first, last] = ikBatchBlock(static_cast<size_t>(samples), used, p);
    v1::WorkspaceRequest part = request;
    part.set_samples(samples);
    part.set_first_sample(static_cast<long long>(first));
    part.set_sample_count(static_cast<long long>(last - first));
    part.set_include_tips(true);  // the merged bounds and hull need every tip
    // Dealt out over the listed replicas, else left to the channel's balancing.
    Client& on = replicas.empty() ? client : *replicas[static_cast<size_t>(p) % replicas.size()];
    threads.emplace_back([&on, part, &results, &statuses, p] {
      statuses[static_cast<size_t>(p)] = on.workspace(part, &results[static_cast<size_t>(p)]);
    });
  }
  for (std::thread& t : threads) t.join();
  for (const grpc::Status& status : statuses)
    if (!status.ok()) return status;

  // Merge in sampling order.
  v1::WorkspaceResult merged;
  std::vector<Vec3> tips;
  for (const v1::WorkspaceResult& r : results) {
    merged.set_samples(merged.samples() + r.samples());
    merged.set_converged(merged.converged() + r.converged());
    merged.set_flagged(merged.flagged() + r.flagged());
    merged.set_cold_solves(merged.cold_solves() + r.cold_solves());
    merged.set_sweeps(merged.sweeps() + r.sweeps());
    for (int i = 0; i + 2 < r.tips_mm_size(); i += 3)
      tips.emplace_back(r.tips_mm(i), r.tips_mm(i + 1), r.tips_mm(i + 2));
    for (const v1::UnansweredSample& u : r.unanswered()) *merged.add_unanswered() = u;
  }
  const v1::WorkspaceResult& first = results.front();
  merged.set_robot(first.robot());
  merged.set_answer(first.answer());
  *merged.mutable_varied() = first.varied();
  *merged.mutable_grid_counts() = first.grid_counts();
  if (!tips.empty()) {
    Vec3 lo = tips.front(), hi = tips.front();
    for (const Vec3& p : tips) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    for (int i = 0; i < 3; ++i) {
      merged.add_min_mm(lo[i]);
      merged.add_max_mm(hi[i]);
    }
  }
  // The same points in the same order as the unsplit call's hull.
  merged.set_volume_mm3(convexHullVolume(tips));
  if (request.include_tips())
    for (const Vec3& p : tips)
      for (int i = 0; i < 3; ++i) merged.add_tips_mm(p[i]);
  const double time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  merged.set_time_s(time_s);
  *result = std::move(merged);
  if (split) *split = {used, time_s};
  return grpc::Status::OK;
}

}  // namespace ccr
