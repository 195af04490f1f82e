// Workspace sampling (each sample cold, or by continuation along a
// serpentine grid path), the paper's section plane and the density map of
// the plot, and dexterity (see reachable_set.hpp; the hull volume is in
// convex_hull.cpp).
#include "ccr/reachable_set.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>

namespace ccr {

// ---------------------------------------------------------------- the grid

long long ActuationGrid::points() const {
  long long p = 1;
  for (int c : counts) p *= c;
  return p;
}

std::vector<int> ActuationGrid::indicesAt(long long k) const {
  // Reflected mixed-radix counting: index i runs backwards whenever the
  // number of completed passes of indices 0..i is odd, so that each step of
  // k changes exactly one index by one.
  const int d = static_cast<int>(counts.size());
  std::vector<int> index(d);
  long long below = 1;  // product of counts of the faster indices
  for (int i = 0; i < d; ++i) {
    const long long raw = (k / below) % counts[i];
    const long long passes = k / (below * counts[i]);
    index[i] = static_cast<int>(passes % 2 ? counts[i] - 1 - raw : raw);
    below *= counts[i];
  }
  return index;
}

std::vector<Actuation> ActuationGrid::actuationAt(const System& system, long long k) const {
  std::vector<Actuation> q;
  actuationAt(system, k, q);
  return q;
}

void ActuationGrid::actuationAt(const System& system, long long k, std::vector<Actuation>& q) const {
  q = base;
  long long below = 1;  // as indicesAt, one index at a time
  for (size_t i = 0; i < inputs.size(); ++i) {
    const long long raw = (k / below) % counts[i];
    const long long passes = k / (below * counts[i]);
    const int index = static_cast<int>(passes % 2 ? counts[i] - 1 - raw : raw);
    below *= counts[i];
    if (counts[i] < 2) continue;  // base holds the clamped nominal value
    const Range r = actuationLimit(system, inputs[i]);
    actuationValue(q, inputs[i]) =
        index == counts[i] - 1 ? r.hi : r.lo + (r.hi - r.lo) * index / (counts[i] - 1);
  }
}

ActuationGrid makeGrid(const System& system, const std::vector<ActuationRef>& inputs, long long samples) {
  ActuationGrid grid;
  grid.inputs = inputs.empty() ? movableActuations(system) : inputs;
  grid.base = clampToLimits(system, system.nominalActuation());
  const int d = static_cast<int>(grid.inputs.size());
  samples = std::max<long long>(1, samples);
  if (d == 0) return grid;
  // Equal counts n = ceil(samples^(1/d)), then lower them one input at a
  // time while the product still covers `samples`.
  int n = std::max(1, static_cast<int>(std::ceil(std::pow(static_cast<double>(samples), 1.0 / d) - 1e-9)));
  auto product = [&](const std::vector<int>& c) {
    long double p = 1;
    for (int v : c) p *= v;
    return p;
  };
  while (n > 1 && std::pow(static_cast<long double>(n - 1), d) >= samples) --n;
  while (std::pow(static_cast<long double>(n), d) < samples) ++n;
  grid.counts.assign(d, n);
  for (bool lowered = true; lowered;) {
    lowered = false;
    for (int i = d - 1; i >= 0; --i) {
      if (grid.counts[i] <= 1) continue;
      --grid.counts[i];
      if (product(grid.counts) >= samples) {
        lowered = true;
      } else {
        ++grid.counts[i];
      }
    }
  }
  return grid;
}

std::vector<long long> pathPositions(const ActuationGrid& grid, long long samples) {
  const long long total = grid.points();
  std::vector<long long> positions;
  positions.reserve(samples);
  if (samples == 1) {
    positions.push_back(0);
    return positions;
  }
  for (long long k = 0; k < samples; ++k) {
    const long double exact = static_cast<long double>(k) * (total - 1) / (samples - 1);
    positions.push_back(std::min<long long>(total - 1, std::llround(exact)));
  }
  return positions;
}

// ---------------------------------------------------------------- workspace

namespace {

using Clock = std::chrono::steady_clock;

double secondsSince(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

/// q0 + s (q1 - q0) over every input.
std::vector<Actuation> blend(const std::vector<Actuation>& q0, const std::vector<Actuation>& q1, double s) {
  std::vector<Actuation> q = q0;
  for (size_t i = 0; i < q.size(); ++i) {
    q[i].insertion_mm += s * (q1[i].insertion_mm - q0[i].insertion_mm);
    q[i].rotation_rad += s * (q1[i].rotation_rad - q0[i].rotation_rad);
    q[i].curvature_per_mm += s * (q1[i].curvature_per_mm - q0[i].curvature_per_mm);
  }
  return q;
}

/// q2 - q1 == q1 - q0 (the same step again), to rounding.
bool sameStep(const std::vector<Actuation>& q0, const std::vector<Actuation>& q1,
              const std::vector<Actuation>& q2) {
  if (q0.size() != q1.size() || q1.size() != q2.size()) return false;
  auto same = [](double a0, double a1, double a2) {
    return std::abs((a2 - a1) - (a1 - a0)) <= 1e-12 * (1.0 + std::abs(a0) + std::abs(a2));
  };
  for (size_t i = 0; i < q0.size(); ++i)
    if (!same(q0[i].insertion_mm, q1[i].insertion_mm, q2[i].insertion_mm) ||
        !same(q0[i].rotation_rad, q1[i].rotation_rad, q2[i].rotation_rad) ||
        !same(q0[i].curvature_per_mm, q1[i].curvature_per_mm, q2[i].curvature_per_mm))
      return false;
  return true;
}

/// What continuation cost (ReachableSetResult's counters).
struct ContinuationCounts {
  long long solves = 0, cold_solves = 0, substeps = 0, sweeps = 0;
};

/// Solves at q by continuation from a converged (q_from, from): one warm
/// solve (from `predicted` first when given), then 2, 4, ... sub-steps, then
/// cold. `scratch` holds the corrector's answer for the branch check (reused:
/// no allocation once it has held a state of this system).
SolveSummary continueTo(const System& system, const std::vector<Actuation>& q,
                        const std::vector<Actuation>* q_from, const SolverState* from,
                        const SolveOptions& warm_options, const SolveOptions& cold_options, int halvings,
                        Workspace& ws, ContinuationCounts& counts, SolverState& scratch,
                        const SolverState* predicted = nullptr) {
  SolveSummary last;  // of the latest solve: the answer, or the cold solve's failure
  auto run = [&](const std::vector<Actuation>& qq, const SolveOptions& o, const SolverState* warm) {
    last = solve(system, qq, o, ws, warm);
    ++counts.solves;
    counts.sweeps += last.sweeps;
    return last.converged;
  };
  if (system.unknownCount() == 0) {  // uncoupled: one sweep, no state
    run(q, warm_options, nullptr);
    return last;
  }
  if (from && from->valid()) {
    if (predicted && run(q, warm_options, predicted)) {
      // The corrector must land near the prediction (as on the assembly
      // path), else it may have jumped to another branch.
      ws.saveState(scratch);
      const double moved = (predicted->unknowns - from->unknowns).norm();
      if ((scratch.unknowns - predicted->unknowns).norm() <=
          0.5 * moved + 1e-9 * (1.0 + from->unknowns.norm()))
        return last;
    }
    if (run(q, warm_options, from)) return last;
    for (int h = 1; h <= halvings; ++h) {
      const int pieces = 1 << h;
      SolverState state = *from;
      bool ok = true;
      for (int p = 1; p <= pieces && ok; ++p) {
        const std::vector<Actuation> q_p =
            p == pieces ? q : blend(*q_from, q, static_cast<double>(p) / pieces);
        ++counts.substeps;
        ok = run(q_p, warm_options, &state);
        if (ok && p < pieces) ws.saveState(state);
      }
      if (ok) return last;
    }
  }
  ++counts.cold_solves;
  run(q, cold_options, nullptr);
  return last;
}

/// Bounds and hull volume of the converged tips.
void finishWorkspace(ReachableSetResult& result) {
  for (const Vec3& p : result.tips_mm) {
    if (&p == &result.tips_mm.front()) {
      result.min_mm = result.max_mm = p;
    } else {
      result.min_mm = result.min_mm.cwiseMin(p);
      result.max_mm = result.max_mm.cwiseMax(p);
    }
  }
  result.hull_volume_mm3 = convexHullVolume(result.tips_mm);
}

/// Throws InvalidInput naming the first option of `wo` that is out of range.
void checkReachableSetOptions(const System& system, const ReachableSetOptions& wo) {
  if (wo.samples < 1 || wo.samples > kMaxWorkspaceSamples)
    throw InvalidInput({"workspace_options.samples", std::to_string(wo.samples) + " is outside [1, " +
                                                         std::to_string(kMaxWorkspaceSamples) + "]"});
  if (wo.tip_robot < 0 || wo.tip_robot >= static_cast<int>(system.robots().size()))
    throw InvalidInput(
        {"workspace_options.tip_robot", std::to_string(wo.tip_robot) + " is not a robot index"});
  if (wo.threads < 1) throw InvalidInput({"workspace_options.threads", "must be at least 1"});
  if (wo.warm_max_iterations < 1)
    throw InvalidInput({"workspace_options.warm_max_iterations", "must be at least 1"});
  if (wo.first_sample < 0 || wo.first_sample >= wo.samples)
    throw InvalidInput(
        {"workspace_options.first_sample",
         std::to_string(wo.first_sample) + " is outside [0, " + std::to_string(wo.samples) + ")"});
  if (wo.sample_count < 0 || wo.sample_count > wo.samples - wo.first_sample)
    throw InvalidInput({"workspace_options.sample_count",
                        std::to_string(wo.sample_count) + " is outside [0, samples - first_sample = " +
                            std::to_string(wo.samples - wo.first_sample) + "]"});
  const bool part = wo.first_sample > 0 || (wo.sample_count > 0 && wo.sample_count < wo.samples);
  if (part && wo.answer != ReachableSetAnswer::kCold)
    throw InvalidInput({"workspace_options.first_sample",
                        "a part of a sampling needs the cold answer (follow-path samples depend on the ones "
                        "before)"});
}

/// Runs work(t) for t = 1 .. threads - 1 on threads of their own and t = 0
/// on this one, each taking indices from `next` until `count`. A failure on
/// any thread sets `next` to `count` so that the others stop at their next
/// index, and is rethrown here once every thread has joined (no thread may
/// outlive the workspaces and outcomes it writes).
template <class Work>
void runOnThreads(int threads, std::atomic<long long>& next, long long count, const Work& work) {
  if (threads == 1) {
    work(0);
    return;
  }
  std::vector<std::thread> pool;
  std::exception_ptr failure;
  std::mutex failure_mutex;
  for (int t = 1; t < threads; ++t)
    pool.emplace_back([&, t] {
      try {
        work(t);
      } catch (...) {
        std::lock_guard<std::mutex> lock(failure_mutex);
        failure = std::current_exception();
        next = count;  // the others stop too
      }
    });
  try {
    work(0);
  } catch (...) {
    next = count;
    for (std::thread& th : pool) th.join();
    throw;
  }
  for (std::thread& th : pool) th.join();
  if (failure) std::rethrow_exception(failure);
}

/// The follow-path predictor's memory: the last three converged samples,
/// newest first, and how many of them (history) follow each other by the
/// same step along the path. Buffers are rotated, not reallocated.
///
/// With every grid point sampled (consecutive path positions), the path
/// runs along rows of the fastest input, each row next to the one before
/// (one step in one slower input). The converged states of the previous
/// row and of the current one, by column, give a better predictor: the
/// difference between neighbouring rows is small and smooth along the
/// row, so it is extrapolated instead of the unknowns themselves.
class PathPredictor {
 public:
  PathPredictor(const ActuationGrid& grid, long long samples)
      : whole_grid_(!grid.inputs.empty() && samples == grid.points()),
        row_length_(whole_grid_ ? grid.counts[0] : 0),
        row_previous_(row_length_),
        row_current_(row_length_),
        have_previous_(row_length_, 0),
        have_current_(row_length_, 0) {}

  /// The predicted state of sample k at actuation q, or nullptr for none
  /// (then continuation starts from the last converged state alone). Call
  /// once per sample, in sampling order.
  const SolverState* predict(long long k, const std::vector<Actuation>& q) {
    column_ = 0;
    if (whole_grid_) {
      const long long raw = k % row_length_;
      column_ = static_cast<int>((k / row_length_) % 2 ? row_length_ - 1 - raw : raw);
      if (k > 0 && raw == 0) {  // a new row
        row_previous_.swap(row_current_);
        have_previous_.swap(have_current_);
        std::fill(have_current_.begin(), have_current_.end(), 0);
      }
    }
    const bool along_row = history_ >= 2 && sameStep(q_hist_[1], q_hist_[0], q);
    const bool three = along_row && history_ >= 3 && sameStep(q_hist_[2], q_hist_[1], q_hist_[0]);
    if (const int in_row = samplesInRow(k, along_row, three); in_row > 0) {
      predictFromPreviousRow(in_row);
      return &predicted_;
    }
    if (along_row) {
      predictAlongRow(three);
      return &predicted_;
    }
    return nullptr;
  }

  /// The last converged actuation (nullptr before the first) and state.
  const std::vector<Actuation>* lastActuation() const { return history_ > 0 ? &q_hist_[0] : nullptr; }
  const SolverState* lastState() const { return &s_hist_[0]; }

  /// The sample just predicted converged at q (taken: swapped with a
  /// buffer), its state in ws.
  void converged(std::vector<Actuation>& q, const Workspace& ws) {
    std::swap(q_hist_[2], q_hist_[1]);
    std::swap(q_hist_[1], q_hist_[0]);
    std::swap(s_hist_[2], s_hist_[1]);
    std::swap(s_hist_[1], s_hist_[0]);
    column_hist_[2] = column_hist_[1], column_hist_[1] = column_hist_[0], column_hist_[0] = column_;
    q_hist_[0].swap(q);
    ws.saveState(s_hist_[0]);
    history_ = std::min(3, history_ + 1);
    if (whole_grid_) {
      row_current_[column_] = s_hist_[0];
      have_current_[column_] = 1;
    }
  }

  /// The sample just predicted failed: no extrapolation across a failure;
  /// continue from the last converged.
  void failed() {
    if (history_ > 0) history_ = 1;
  }

 private:
  /// How many of the last samples lie on this row with their neighbour in
  /// the previous row known (0 .. 3).
  int samplesInRow(long long k, bool along_row, bool three) const {
    int in_row = 0;
    if (whole_grid_ && have_previous_[column_] && history_ >= 1 && k % row_length_ > 0) {
      in_row = 1;
      if (along_row && have_previous_[column_hist_[1]] && k % row_length_ > 1) in_row = 2;
      if (in_row == 2 && three && have_previous_[column_hist_[2]] && k % row_length_ > 2) in_row = 3;
      if (!have_previous_[column_hist_[0]]) in_row = 0;
    }
    return in_row;
  }

  /// unknowns(row, c) = unknowns(previous row, c) + D(c), D extrapolated
  /// along the row from the samples before (constant, linear, quadratic).
  void predictFromPreviousRow(int in_row) {
    auto D = [&](int j) { return s_hist_[j].unknowns - row_previous_[column_hist_[j]].unknowns; };
    if (in_row == 3)
      difference_ = 3.0 * (D(0) - D(1)) + D(2);
    else if (in_row == 2)
      difference_ = 2.0 * D(0) - D(1);
    else
      difference_ = D(0);
    predicted_ = s_hist_[0];
    predicted_.unknowns = row_previous_[column_].unknowns + difference_;
  }

  /// Along a row of the serpentine the step repeats: extrapolate the
  /// unknowns, quadratically from three samples (error third order in the
  /// step), else linearly from two (a secant). The prediction keeps the
  /// newest state's coupling Jacobian.
  void predictAlongRow(bool three) {
    predicted_ = s_hist_[0];
    if (three)
      predicted_.unknowns = 3.0 * (s_hist_[0].unknowns - s_hist_[1].unknowns) + s_hist_[2].unknowns;
    else
      predicted_.unknowns = 2.0 * s_hist_[0].unknowns - s_hist_[1].unknowns;
  }

  std::vector<Actuation> q_hist_[3];
  SolverState s_hist_[3];
  int column_hist_[3] = {0, 0, 0};
  int history_ = 0;
  const bool whole_grid_;
  const int row_length_;
  std::vector<SolverState> row_previous_, row_current_;
  std::vector<char> have_previous_, have_current_;
  int column_ = 0;  ///< of the sample just predicted
  SolverState predicted_;
  Eigen::VectorXd difference_;
};

/// One call of sampleReachableSet after its options are checked: the grid,
/// its path positions, the samples [begin, end) this call takes and the
/// result they fill.
class ReachableSetSampling {
 public:
  ReachableSetSampling(const System& system, const SolveOptions& options, const ReachableSetOptions& wo,
                       Workspace& ws)
      : system_(system),
        options_(options),
        wo_(wo),
        ws_(ws),
        begin_(wo.first_sample),
        end_(wo.sample_count > 0 ? begin_ + wo.sample_count : wo.samples),
        grid_(makeGrid(system, wo.vary, wo.samples)),
        positions_(pathPositions(grid_, wo.samples)) {
    result_.answer = wo.answer;
    result_.varied = grid_.inputs;
    result_.grid_counts = grid_.counts;
    result_.samples = end_ - begin_;
    result_.tips_mm.reserve(static_cast<size_t>(std::min<long long>(end_ - begin_, 1 << 20)));
    result_.tip_path_positions.reserve(result_.tips_mm.capacity());
  }

  /// Each sample on its own: the cold solve at its actuation, exactly as
  /// `ccr solve` makes it (same function, same options), so the order does
  /// not matter and no sample depends on another; hence also `threads`
  /// workspaces solving a block of samples at once, the block's outcomes
  /// then taken in sampling order (the same result for any thread count).
  ReachableSetResult sampleCold() {
    const int threads = static_cast<int>(std::clamp<long long>(wo_.threads, 1, end_ - begin_));
    const long long block = std::min<long long>(end_ - begin_, 256LL * threads);
    std::vector<ColdOutcome> outcomes(static_cast<size_t>(block));
    std::vector<Workspace> more;  // the other threads' workspaces
    for (int t = 1; t < threads; ++t) more.emplace_back(system_);
    std::vector<std::vector<Actuation>> qs(static_cast<size_t>(threads));
    for (long long first = begin_; first < end_; first += block) {
      const long long count = std::min(block, end_ - first);
      std::atomic<long long> next{0};
      auto work = [&](int t) {
        Workspace& w = t == 0 ? ws_ : more[static_cast<size_t>(t - 1)];
        for (long long i = next++; i < count; i = next++) {
          grid_.actuationAt(system_, positions_[first + i], qs[static_cast<size_t>(t)]);
          ColdOutcome& o = outcomes[static_cast<size_t>(i)];
          o.summary = solve(system_, qs[static_cast<size_t>(t)], options_, w);
          if (o.summary.converged) o.tip_mm = tipPose(system_, w, wo_.tip_robot).position_mm;
        }
      };
      runOnThreads(threads, next, count, work);
      for (long long i = 0; i < count; ++i) takeColdOutcome(first + i, outcomes[static_cast<size_t>(i)]);
    }
    return std::move(result_);
  }

  /// Every sample by continuation from the last converged one along the
  /// grid path (continueTo), from a PathPredictor's prediction when it has
  /// one, with warm solves cut at warm_max_iterations.
  ReachableSetResult followPath() {
    SolveOptions warm_options = options_;
    warm_options.max_iterations = std::min(options_.max_iterations, wo_.warm_max_iterations);
    ContinuationCounts counts;
    PathPredictor predictor(grid_, wo_.samples);
    SolverState scratch;
    std::vector<Actuation> q;
    for (long long k = 0; k < wo_.samples; ++k) {
      grid_.actuationAt(system_, positions_[k], q);
      const SolverState* prediction = predictor.predict(k, q);
      const SolveSummary s =
          continueTo(system_, q, predictor.lastActuation(), predictor.lastState(), warm_options, options_,
                     wo_.max_substep_halvings, ws_, counts, scratch, prediction);
      if (s.converged) {
        answered(k, s, tipPose(system_, ws_, wo_.tip_robot).position_mm);
        predictor.converged(q, ws_);
      } else {
        unanswered(k, s);
        predictor.failed();
      }
      if (wo_.progress) wo_.progress(k + 1, wo_.samples);
    }
    result_.solves = counts.solves;
    result_.cold_solves = counts.cold_solves;
    result_.substeps = counts.substeps;
    result_.sweeps = counts.sweeps;
    return std::move(result_);
  }

 private:
  struct ColdOutcome {
    SolveSummary summary;
    Vec3 tip_mm = Vec3::Zero();
  };

  /// Sample k's cold solve into the result, in sampling order.
  void takeColdOutcome(long long k, const ColdOutcome& o) {
    ++result_.solves;
    ++result_.cold_solves;
    result_.sweeps += o.summary.sweeps;
    if (o.summary.converged)
      answered(k, o.summary, o.tip_mm);
    else
      unanswered(k, o.summary);
    if (wo_.progress) wo_.progress(k + 1 - begin_, end_ - begin_);
  }

  void answered(long long k, const SolveSummary& s, const Vec3& tip_mm) {
    ++result_.converged;
    result_.flagged += s.branch_ambiguous;
    result_.tips_mm.push_back(tip_mm);
    result_.tip_path_positions.push_back(positions_[k]);
  }

  void unanswered(long long k, const SolveSummary& s) {
    UnansweredSample u;
    u.sample = k;
    u.path_position = positions_[k];
    u.termination = s.termination;
    u.residual_position_mm = s.residual_position_mm;
    u.residual_orientation_rad = s.residual_orientation_rad;
    result_.unanswered.push_back(u);
  }

  const System& system_;
  const SolveOptions& options_;
  const ReachableSetOptions& wo_;
  Workspace& ws_;
  const long long begin_, end_;  ///< the samples this call takes: [begin, end) of the whole sampling
  const ActuationGrid grid_;
  const std::vector<long long> positions_;
  ReachableSetResult result_;
};

}  // namespace

const char* reachableSetAnswerName(ReachableSetAnswer answer) {
  return answer == ReachableSetAnswer::kCold ? "COLD" : "FOLLOW_PATH";
}

ReachableSetResult sampleReachableSet(const System& system, const SolveOptions& options,
                                      const ReachableSetOptions& wo, Workspace& ws) {
  const auto start = Clock::now();
  checkReachableSetOptions(system, wo);
  ReachableSetSampling sampling(system, options, wo, ws);
  ReachableSetResult result =
      wo.answer == ReachableSetAnswer::kCold ? sampling.sampleCold() : sampling.followPath();
  finishWorkspace(result);
  result.time_s = secondsSince(start);
  return result;
}

std::vector<IkSeed> buildIkSeeds(const System& system, const SolveOptions& options, long long samples,
                                 int tip_robot, Workspace& ws, const std::vector<ActuationRef>& inputs,
                                 const std::vector<Actuation>* base) {
  if (samples < 1 || samples > kMaxWorkspaceSamples)
    throw InvalidInput({"samples", std::to_string(samples) + " is outside [1, " +
                                       std::to_string(kMaxWorkspaceSamples) + "]"});
  if (tip_robot < 0 || tip_robot >= static_cast<int>(system.robots().size()))
    throw InvalidInput({"tip_robot", std::to_string(tip_robot) + " is not a robot index"});
  ActuationGrid grid = makeGrid(system, inputs, samples);
  if (base) {
    if (auto error = system.checkActuation(*base)) throw InvalidInput(*error);
    grid.base = clampToLimits(system, *base);
  }
  SolveOptions warm_options = options;
  warm_options.max_iterations = std::min(options.max_iterations, 30);
  std::vector<IkSeed> seeds;
  std::vector<Actuation> last_q;
  SolverState last_state;
  ContinuationCounts counts;
  SolverState scratch;
  for (long long k : pathPositions(grid, samples)) {
    // Cut short by the caller's cancel or deadline: the seeds so far (each
    // further solve would return at once, but hundreds of them add up).
    if ((options.cancel && options.cancel->load()) ||
        (options.deadline != std::chrono::steady_clock::time_point::max() &&
         std::chrono::steady_clock::now() >= options.deadline))
      break;
    std::vector<Actuation> q = grid.actuationAt(system, k);
    if (!continueTo(system, q, last_state.valid() ? &last_q : nullptr, &last_state, warm_options, options, 3,
                    ws, counts, scratch)
             .converged)
      continue;
    IkSeed seed;
    seed.state = ws.state();
    seed.tip = tipPose(system, ws, tip_robot);
    seed.actuation = q;
    last_q = q;
    last_state = seed.state;
    seeds.push_back(std::move(seed));
  }
  return seeds;
}

CaseSpec singleRobotCase(const CaseSpec& spec, const std::string& name, const std::string& field) {
  const RobotSpec* robot = nullptr;
  for (const RobotSpec& r : spec.robots)
    if (r.name == name) robot = &r;
  if (!robot) {
    std::string names;
    for (const RobotSpec& r : spec.robots) names += (names.empty() ? "" : ", ") + r.name;
    throw InvalidInput({field, "no robot named \"" + name + "\" (robots: " + names + ")"});
  }
  CaseSpec single;
  single.robots = {*robot};
  for (const LoadSpec& load : spec.loads)
    if (!load.at.isObject() && load.at.robot == name) single.loads.push_back(load);
  single.solver = spec.solver;
  single.solver.initial_wrench.clear();  // per coupling; there are none now
  single.shape_points = spec.shape_points;
  return single;
}

// ---------------------------------------------------------------- section plane

SectionPlane midPlane(const System& system) {
  SectionPlane plane;
  const Robot& first = system.robots().front();
  plane.origin = first.base.p;
  plane.v = first.base.R.col(2);
  Vec3 lateral = first.base.R.col(0);
  if (system.robots().size() > 1) {
    const Vec3 to_second = system.robots()[1].base.p - first.base.p;
    const Vec3 across = to_second - plane.v * plane.v.dot(to_second);
    if (across.norm() > 1e-9 * (1.0 + to_second.norm())) lateral = across;
  }
  plane.u = (lateral - plane.v * plane.v.dot(lateral)).normalized();
  return plane;
}

std::vector<std::pair<double, double>> sectionPoints(const SectionPlane& plane,
                                                     const std::vector<Vec3>& points, double half_width_mm) {
  std::vector<std::pair<double, double>> out;
  if (points.empty()) return out;
  const Vec3 normal = plane.normal();
  if (half_width_mm < 0.0) {
    Vec3 lo = points[0], hi = points[0];
    for (const Vec3& p : points) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    half_width_mm = 0.02 * (hi - lo).norm() + 1e-9;
  }
  for (const Vec3& p : points)
    if (std::abs(normal.dot(p - plane.origin)) <= half_width_mm) out.push_back(plane.project(p));
  return out;
}

DensityMap densityMap(const std::vector<std::pair<double, double>>& points, int cells_across) {
  DensityMap map;
  if (points.empty()) return map;
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const auto& [x, y] : points) {
    xlo = std::min(xlo, x), xhi = std::max(xhi, x);
    ylo = std::min(ylo, y), yhi = std::max(yhi, y);
  }
  const double span = std::max(xhi - xlo, yhi - ylo);
  cells_across = std::max(1, cells_across);
  map.cell = span > 0.0 ? span / cells_across : 1.0;
  map.x0 = xlo, map.y0 = ylo;
  // One more cell than the span needs, so that the largest point falls inside.
  map.nx = std::min(cells_across, static_cast<int>((xhi - xlo) / map.cell)) + 1;
  map.ny = std::min(cells_across, static_cast<int>((yhi - ylo) / map.cell)) + 1;
  map.counts.assign(static_cast<size_t>(map.nx) * map.ny, 0);
  for (const auto& [x, y] : points) {
    const int ix = std::clamp(static_cast<int>((x - xlo) / map.cell), 0, map.nx - 1);
    const int iy = std::clamp(static_cast<int>((y - ylo) / map.cell), 0, map.ny - 1);
    ++map.counts[static_cast<size_t>(ix + map.nx * iy)];
  }
  return map;
}

std::vector<std::vector<std::pair<double, double>>> occupiedOutline(const DensityMap& map) {
  // Directed cell edges with the occupied cell on their left, between
  // lattice corners (i, j), key i + (nx + 1) j; chained end to start.
  struct Edge {
    long long from, to;
  };
  const long long stride = map.nx + 1;
  auto corner = [&](int i, int j) { return i + stride * j; };
  std::vector<Edge> edges;
  for (int iy = 0; iy < map.ny; ++iy)
    for (int ix = 0; ix < map.nx; ++ix) {
      if (map.at(ix, iy) == 0) continue;
      if (map.at(ix, iy - 1) == 0) edges.push_back({corner(ix, iy), corner(ix + 1, iy)});
      if (map.at(ix + 1, iy) == 0) edges.push_back({corner(ix + 1, iy), corner(ix + 1, iy + 1)});
      if (map.at(ix, iy + 1) == 0) edges.push_back({corner(ix + 1, iy + 1), corner(ix, iy + 1)});
      if (map.at(ix - 1, iy) == 0) edges.push_back({corner(ix, iy + 1), corner(ix, iy)});
    }
  std::unordered_multimap<long long, size_t> starting;
  for (size_t e = 0; e < edges.size(); ++e) starting.emplace(edges[e].from, e);
  std::vector<char> used(edges.size(), 0);
  auto point = [&](long long key) {
    return std::pair<double, double>(map.x0 + map.cell * static_cast<double>(key % stride),
                                     map.y0 + map.cell * static_cast<double>(key / stride));
  };
  std::vector<std::vector<std::pair<double, double>>> outline;
  for (size_t first = 0; first < edges.size(); ++first) {
    if (used[first]) continue;
    std::vector<std::pair<double, double>> line{point(edges[first].from)};
    for (size_t e = first;;) {
      used[e] = 1;
      line.push_back(point(edges[e].to));
      size_t next = edges.size();
      const auto range = starting.equal_range(edges[e].to);
      for (auto it = range.first; it != range.second; ++it)
        if (!used[it->second]) {
          next = it->second;
          break;
        }
      if (next == edges.size()) break;
      e = next;
    }
    outline.push_back(std::move(line));
  }
  return outline;
}

// ---------------------------------------------------------------- dexterity

std::pair<Vec3, double> enclosingCone(const std::vector<Vec3>& directions) {
  if (directions.empty()) return {Vec3::UnitZ(), 0.0};
  // One direction is its own cone; normalising a mean of one could move it
  // by an ulp and report a cone of 1e-17 degrees.
  if (directions.size() == 1) return {directions.front(), 0.0};
  auto halfAngle = [&](const Vec3& axis) {
    double worst = 0.0;
    for (const Vec3& d : directions) worst = std::max(worst, std::atan2(axis.cross(d).norm(), axis.dot(d)));
    return worst;
  };
  Vec3 mean = Vec3::Zero();
  for (const Vec3& d : directions) mean += d;
  Vec3 best = mean.norm() > 1e-12 ? Vec3(mean.normalized()) : directions.front();
  double best_angle = halfAngle(best);
  // Badoiu-Clarkson: step toward the farthest direction by 1/(k+1).
  Vec3 axis = best;
  for (int k = 1; k <= 200; ++k) {
    const Vec3* far = &directions.front();
    double far_angle = -1.0;
    for (const Vec3& d : directions)
      if (double a = std::atan2(axis.cross(d).norm(), axis.dot(d)); a > far_angle) far_angle = a, far = &d;
    const Vec3 moved = axis + (*far - axis) / (k + 1.0);
    if (moved.norm() < 1e-12) break;
    axis = moved.normalized();
    if (double a = halfAngle(axis); a < best_angle) best_angle = a, best = axis;
  }
  return {best, best_angle};
}

std::vector<std::vector<Vec3>> robotCentrelines(const System& system, const std::vector<Actuation>& q,
                                                const SolveOptions& options, Workspace& ws, int points) {
  const Solution solution = extractSolution(system, q, options, ws, points);
  std::vector<std::vector<Vec3>> lines;
  for (const RobotResult& robot : solution.robots) {
    std::vector<Vec3> line;
    for (const ShapeSample& s : robot.shape) line.push_back(s.position_mm);
    lines.push_back(std::move(line));
  }
  return lines;
}

DexterityResult sampleDexterity(const System& system, const std::vector<Actuation>& q_start,
                                const Vec3& point_mm, const SolveOptions& options,
                                const DexterityOptions& dopt, Workspace& ws) {
  const auto start = Clock::now();
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(point_mm[i]))
      throw InvalidInput({"point_mm[" + std::to_string(i) + "]", "must be a finite number"});
  if (dopt.samples < 1 || dopt.samples > kMaxWorkspaceSamples)
    throw InvalidInput({"dexterity_options.samples", std::to_string(dopt.samples) + " is outside [1, " +
                                                         std::to_string(kMaxWorkspaceSamples) + "]"});
  const int robots = static_cast<int>(system.robots().size());
  if (dopt.tip_robot < 0 || dopt.tip_robot >= robots)
    throw InvalidInput(
        {"dexterity_options.tip_robot", std::to_string(dopt.tip_robot) + " is not a robot index"});

  // Swept inputs: the others' movable ones by default; IK: the tip robot's.
  std::vector<ActuationRef> swept = dopt.vary;
  if (swept.empty())
    for (const ActuationRef& ref : movableActuations(system))
      if (ref.robot != dopt.tip_robot) swept.push_back(ref);
  IkOptions ik = dopt.ik;
  ik.tip_robot = dopt.tip_robot;
  if (ik.free.empty()) {
    for (const ActuationRef& ref : movableActuations(system))
      if (std::find(swept.begin(), swept.end(), ref) == swept.end()) ik.free.push_back(ref);
    // An empty free set means "everything" to the IK, which would then move
    // the swept inputs too.
    if (ik.free.empty() && !swept.empty())
      throw InvalidInput({"dexterity_options.vary",
                          "sweeps every movable input: none is left for IK to hold the tip on the point"});
  }

  DexterityResult result;
  result.samples = dopt.samples;
  IkTarget target;
  target.position_mm = point_mm;

  // Onto the point first, with everything free, from the start actuation.
  IkOptions first = ik;
  first.free.clear();
  IkSummary at_point = solveIk(system, q_start, target, options, first, ws);
  ActuationGrid grid = makeGrid(system, swept, swept.empty() ? 1 : dopt.samples);
  const long long samples = swept.empty() ? 1 : dopt.samples;
  result.samples = samples;
  std::vector<long long> positions = pathPositions(grid, samples);
  std::vector<Actuation> last_q = at_point.converged ? at_point.actuation : clampToLimits(system, q_start);
  SolverState last_state = at_point.state;
  std::vector<SolverState> reached_states;  // for the shapes, each on its own branch
  for (long long k = 0; k < samples; ++k) {
    std::vector<Actuation> q = last_q;
    const std::vector<Actuation> grid_q = grid.actuationAt(system, positions[k]);
    for (const ActuationRef& ref : swept) actuationValue(q, ref) = actuationValue(grid_q, ref);
    // Move the swept inputs by continuation, then IK holds the point.
    ContinuationCounts counts;
    SolveOptions warm_options = options;
    warm_options.max_iterations = std::min(options.max_iterations, 30);
    SolverState scratch;
    bool ok = continueTo(system, q, last_state.valid() ? &last_q : nullptr, &last_state, warm_options,
                         options, 3, ws, counts, scratch)
                  .converged;
    if (ok) {
      const SolverState moved = ws.state();
      const IkSummary s = solveIk(system, q, target, options, ik, ws, &moved);
      ok = s.converged;
      if (ok) {
        DexteritySample sample;
        sample.actuation = s.actuation;
        sample.tip_mm = s.tip.position_mm;
        sample.direction = s.tip.orientation.normalized().toRotationMatrix().col(2);
        result.reached.push_back(sample);
        reached_states.push_back(s.state);
        last_q = s.actuation;
        last_state = s.state;
      }
    }
    if (dopt.progress) dopt.progress(k + 1, samples);
  }
  result.converged = static_cast<long long>(result.reached.size());
  std::vector<Vec3> directions;
  for (const DexteritySample& s : result.reached) directions.push_back(s.direction);
  const auto [axis, half_angle] = enclosingCone(directions);
  result.cone_axis = axis;
  result.cone_half_angle_deg = half_angle * 180.0 / M_PI;
  // Shapes of a few reached samples, spread over the sweep.
  const int kept = std::min<int>(dopt.shapes_kept, static_cast<int>(result.reached.size()));
  for (int j = 0; j < kept; ++j) {
    const size_t idx = kept == 1 ? 0 : j * (result.reached.size() - 1) / (kept - 1);
    const std::vector<Actuation>& q = result.reached[idx].actuation;
    if (solve(system, q, options, ws, &reached_states[idx]).converged)
      result.shapes.push_back(robotCentrelines(system, q, options, ws, dopt.shape_points));
  }
  result.time_s = secondsSince(start);
  return result;
}

}  // namespace ccr
