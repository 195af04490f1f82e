// How the solver behaves, beyond where it lands: plain LM from initial
// wrenches of many magnitudes (the paper's Fig. 3 / Table II study), warm
// starts along a trajectory, honest non-convergence reports, detection of a
// bifurcation on the assembly path (docs/model.md), no heap traffic in a
// repeated solve, and actuation checks that name the offending field.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <new>
#include <string>
#include <utility>
#include <vector>

#include "case_test_names.hpp"
#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/options.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/reference_path.hpp"
#include "sanitizer_build.hpp"
#include "study/study_draws.hpp"

// ------------------------------------------------------ allocation counter
//
// Global operator new/delete are replaced for the whole test binary; they
// count only while `g_counting` is set, around the measured calls. Eigen's
// dynamic matrices allocate with std::malloc, not operator new, so on glibc
// (when no sanitizer owns malloc) malloc/calloc/realloc are interposed as
// well and forwarded to glibc's own implementation (operator new then
// counts through malloc, once). posix_memalign is not interposed, so the
// aligned operator new counts itself.
#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define CCR_TEST_SANITIZED_MALLOC 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define CCR_TEST_SANITIZED_MALLOC 1
#endif

#if defined(__GLIBC__) && !defined(CCR_TEST_SANITIZED_MALLOC)
#define CCR_TEST_COUNTS_MALLOC 1
#endif

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};

inline void countAllocation() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}

void* allocate(std::size_t size) {
#ifndef CCR_TEST_COUNTS_MALLOC
  countAllocation();  // else the malloc below counts it
#endif
  void* p = std::malloc(size == 0 ? 1 : size);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

void* allocateAligned(std::size_t size, std::align_val_t alignment) {
  countAllocation();
  void* p = nullptr;
  const std::size_t a = std::max(static_cast<std::size_t>(alignment), sizeof(void*));
  if (posix_memalign(&p, a, size == 0 ? 1 : size) != 0) throw std::bad_alloc();
  return p;
}
}  // namespace

void* operator new(std::size_t size) { return allocate(size); }
void* operator new[](std::size_t size) { return allocate(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  try {
    return allocate(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  try {
    return allocate(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t size, std::align_val_t a) { return allocateAligned(size, a); }
void* operator new[](std::size_t size, std::align_val_t a) { return allocateAligned(size, a); }
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return allocateAligned(size, a);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return allocateAligned(size, a);
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }

#ifdef CCR_TEST_COUNTS_MALLOC
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t size) noexcept {
  countAllocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  countAllocation();
  return __libc_calloc(count, size);
}
void* realloc(void* p, std::size_t size) noexcept {
  countAllocation();
  return __libc_realloc(p, size);
}
void free(void* p) noexcept { __libc_free(p); }
}
#endif

namespace ccr {
namespace {

using test::sanitizerBuild;

CaseSpec loadCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name + ".json");
}

const Vec3 kAssembledTip(-64.484824, 0.0, 166.461684);  // the assembled one

// ------------------------------------------------ convergence study

/// The paper's Fig. 3 / Table II study on its own case: plain LM (no
/// continuation) from six initial coupling wrenches (point b's local frame)
/// spanning five orders of magnitude, in the plane of the case like its
/// answer (force in d1-d3, moment about d2), with the signs varied; both
/// formulations. Prints the table; every run is returned.
struct StudyRow {
  int guess = 0;
  Formulation formulation = Formulation::kSnd;
  InitialWrench wrench;
  SolveSummary summary;
  double tip_distance_mm = 0.0;  // from the assembled equilibrium
};

std::vector<StudyRow> runConvergenceStudy() {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  const std::vector<InitialWrench> guesses = {
      {1e-3 * Vec3(0.6, 0.0, -0.8), Vec3(0.0, 1e-2, 0.0)},
      {1e-2 * Vec3(-0.8, 0.0, -0.6), Vec3(0.0, -1e-1, 0.0)},
      {1e-1 * Vec3(0.6, 0.0, 0.8), Vec3(0.0, 1.0, 0.0)},
      {1.0 * Vec3(-0.6, 0.0, -0.8), Vec3(0.0, 10.0, 0.0)},
      {10.0 * Vec3(0.8, 0.0, -0.6), Vec3(0.0, -100.0, 0.0)},
      {100.0 * Vec3(-0.8, 0.0, 0.6), Vec3(0.0, 1000.0, 0.0)},
  };
  std::vector<StudyRow> rows;
  std::cout << std::left << std::setw(6) << "guess" << std::setw(9) << "|F| N" << std::setw(10) << "|M| N.mm"
            << std::setw(10) << "form." << std::setw(6) << "conv" << std::setw(16) << "termination"
            << std::right << std::setw(6) << "iter" << std::setw(8) << "sweeps" << std::setw(11) << "residual"
            << std::setw(17) << "tip - assembled"
            << "\n";
  for (Formulation formulation : {Formulation::kSnd, Formulation::kUnscaled}) {
    for (size_t g = 0; g < guesses.size(); ++g) {
      SolveOptions options = spec.solver;
      options.formulation = formulation;
      options.initial_wrench = {guesses[g]};
      StudyRow row;
      row.guess = static_cast<int>(g) + 1;
      row.formulation = formulation;
      row.wrench = guesses[g];
      row.summary = solve(system, q, options, ws);
      const Solution sol = extractSolution(system, q, options, ws, 0);
      row.tip_distance_mm = (sol.robots[0].tip.position_mm - kAssembledTip).norm();
      const SolveSummary& s = row.summary;
      std::cout << std::left << std::setw(6) << row.guess << std::setw(9) << std::setprecision(3)
                << guesses[g].force_n.norm() << std::setw(10) << guesses[g].moment_nmm.norm() << std::setw(10)
                << (formulation == Formulation::kSnd ? "SND" : "UNSCALED") << std::setw(6)
                << (s.converged ? "yes" : "no") << std::setw(16) << terminationName(s.termination)
                << std::right << std::setw(6) << s.iterations << std::setw(8) << s.sweeps << std::setw(11)
                << std::scientific << std::setprecision(2) << s.residual_dimensionless << std::defaultfloat
                << std::setw(14) << std::setprecision(4) << row.tip_distance_mm << " mm\n";
      rows.push_back(row);
    }
  }
  std::cout << std::setprecision(6);
  return rows;
}

/// What holds today: every run is a plain LM run; SND converges from the
/// three smaller guesses (up to 0.1 N and 1 N*mm) and lands on the assembled
/// equilibrium. The unscaled baseline is only reported (the paper: it left
/// the robots detached for far guesses); measured here it converges from
/// none of the three small guesses (it stalls at a residual ~0.55, where the
/// gradient of |r|^2 vanishes: mm and rad residuals weighted as they come).
TEST(SolverBehaviour, ConvergenceStudyFromInitialWrenches) {
  const std::vector<StudyRow> rows = runConvergenceStudy();
  ASSERT_EQ(rows.size(), 12u);
  for (const StudyRow& row : rows) {
    const std::string label = std::string(row.formulation == Formulation::kSnd ? "SND" : "UNSCALED") +
                              " from guess " + std::to_string(row.guess);
    EXPECT_FALSE(row.summary.warm_started) << label;
    EXPECT_EQ(row.summary.continuation_steps, 0) << label;  // plain LM, no path
    EXPECT_GE(row.summary.iterations, 1) << label;          // it ran
    if (row.formulation == Formulation::kSnd && row.guess <= 3) {
      EXPECT_TRUE(row.summary.converged) << label;
      EXPECT_LE(row.summary.residual_dimensionless, SolveOptions{}.tolerance) << label;
      EXPECT_LE(row.tip_distance_mm, 1e-3) << label;
    }
  }
}

/// The paper's claim (Fig. 3, Table II) in its own terms: initial guesses for
/// the SND vectors N_C, M_C (Algorithm 2), here 1e-3, 1e-2, 1e-1 and 1 SND
/// units (0.038 N and 6.3 N*mm on the paper's catheters) in six directions
/// each; SND plain LM converges from every one of the 24, the unscaled
/// formulation from the same physical guesses is reported. Measured beyond
/// this range: at 3 and 10 SND units (the solution's own order: 7 and 2.6)
/// SND converges from 4 and 5 of 6 (local minima of |r|^2 otherwise, and on
/// other equilibria); the physical study above shows 1 N and 10 N failing.
TEST(SolverBehaviour, SndConvergesFromGuessesSpanningOrdersOfMagnitude) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  const double L = system.sndLengthScale_mm(q), EI = system.sndRigidityScale_nmm2();
  const double force_unit = EI / (L * L), moment_unit = EI / L;
  const Vec3 directions[6] = {Vec3(0.6, 0, -0.8),  Vec3(-0.8, 0, -0.6), Vec3(0.6, 0, 0.8),
                              Vec3(-0.6, 0, -0.8), Vec3(0.8, 0, -0.6),  Vec3(-0.8, 0, 0.6)};
  const double moment_signs[6] = {1, -1, 1, 1, -1, 1};
  int unscaled_converged = 0, runs = 0;
  for (double magnitude : {1e-3, 1e-2, 1e-1, 1.0}) {
    for (int d = 0; d < 6; ++d) {
      const InitialWrench guess{magnitude * force_unit * directions[d],
                                Vec3(0.0, moment_signs[d] * magnitude * moment_unit, 0.0)};
      SolveOptions options = spec.solver;
      options.initial_wrench = {guess};
      const SolveSummary snd = solve(system, q, options, ws);
      EXPECT_TRUE(snd.converged) << "SND from " << magnitude << " SND units, direction " << d << ": "
                                 << snd.briefReport();
      EXPECT_LE(snd.residual_dimensionless, options.tolerance);
      EXPECT_EQ(snd.continuation_steps, 0);
      options.formulation = Formulation::kUnscaled;
      const SolveSummary unscaled = solve(system, q, options, ws);
      unscaled_converged += unscaled.converged ? 1 : 0;
      ++runs;
      std::cout << "guess " << magnitude << " SND units, direction " << d << ": SND " << snd.iterations
                << " it / " << snd.sweeps << " sweeps; unscaled "
                << (unscaled.converged ? "converged" : "FAILED") << " ("
                << terminationName(unscaled.termination) << ", " << unscaled.iterations << " it)\n";
    }
  }
  std::cout << "unscaled converged from " << unscaled_converged << " of " << runs << " guesses\n";
}

/// Plain LM from a zero wrench (no guess at all) also reaches the assembled
/// equilibrium on the paper case.
TEST(SolverBehaviour, SndPlainLmFromZeroWrenchReachesTheAssembledEquilibrium) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  SolveOptions options = spec.solver;
  options.initial_wrench = {InitialWrench{}};
  const SolveSummary s = solve(system, q, options, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_EQ(s.continuation_steps, 0);
  const Solution sol = extractSolution(system, q, options, ws, 0);
  EXPECT_LE((sol.robots[0].tip.position_mm - kAssembledTip).norm(), 1e-3);
}

// ---------------------------------------------------------- warm starts

std::vector<Actuation> shorter(std::vector<Actuation> q, double mm) {
  for (Actuation& a : q) a.insertion_mm -= mm;
  return q;
}

/// The cases under tests/data, as test parameters.
const auto kEveryCaseInTestData = ::testing::Values(
    "paper-supportive", "public-weld-3d", "public-revolute-3d", "public-single-loaded", "public-comanip");

class WarmStart : public ::testing::TestWithParam<const char*> {};

/// From the converged state at q, a solve at every insertion 1 mm shorter
/// converges in a few iterations, without the path, on the same branch
/// (the tip moves < 2 mm), and equals a cold solve there when the cold one
/// is on the same branch.
TEST_P(WarmStart, NearbyActuationStaysOnTheBranch) {
  const CaseSpec spec = loadCase(GetParam());
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const Solution start = extractSolution(system, q, spec.solver, ws, 0);
  const SolverState state = ws.state();
  ASSERT_TRUE(state.valid());

  const std::vector<Actuation> q1 = shorter(q, 1.0);
  ASSERT_FALSE(system.checkActuation(q1).has_value());
  const SolveSummary warm = solve(system, q1, spec.solver, ws, &state);
  ASSERT_TRUE(warm.converged) << warm.briefReport();
  EXPECT_TRUE(warm.warm_started);
  EXPECT_EQ(warm.continuation_steps, 0);
  EXPECT_LE(warm.iterations, 10);
  EXPECT_LE(warm.residual_dimensionless, spec.solver.tolerance);
  const Solution moved = extractSolution(system, q1, spec.solver, ws, 0);
  const double move = (moved.robots[0].tip.position_mm - start.robots[0].tip.position_mm).norm();
  EXPECT_LT(move, 2.0);
  EXPECT_GT(move, 0.1);  // it did move

  Workspace cold_ws(system);
  const SolveSummary cold = solve(system, q1, spec.solver, cold_ws);
  ASSERT_TRUE(cold.converged);
  EXPECT_FALSE(cold.warm_started);
  const Solution cold_sol = extractSolution(system, q1, spec.solver, cold_ws, 0);
  const double cold_move = (cold_sol.robots[0].tip.position_mm - start.robots[0].tip.position_mm).norm();
  std::cout << GetParam() << ": warm " << warm.iterations << " it / " << warm.sweeps << " sweeps (cold "
            << cold.iterations << " it / " << cold.sweeps << " sweeps), tip moved " << move
            << " mm, warm vs cold "
            << (moved.robots[0].tip.position_mm - cold_sol.robots[0].tip.position_mm).norm() << " mm\n";
  if (cold_move < 2.0) {
    EXPECT_LE((moved.robots[0].tip.position_mm - cold_sol.robots[0].tip.position_mm).norm(), 1e-6);
    for (size_t c = 0; c < moved.couplings.size(); ++c)
      EXPECT_LE((moved.couplings[c].force_n - cold_sol.couplings[c].force_n).norm(), 1e-8);
  }
}

/// A state with its actuation tangent (addActuationTangent) starts a warm
/// solve at the first-order prediction: the same equilibrium as the plain
/// warm start, in no more iterations. The tangent itself is the implicit
/// function theorem's dx/dq (tipJacobian's, by central differences).
TEST_P(WarmStart, ActuationTangentPredictsTheMovedEquilibrium) {
  const CaseSpec spec = loadCase(GetParam());
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  SolverState plain;
  ws.saveState(plain);  // no tangent at all
  SolverState with_tangent = plain;
  const SolverState with_motion_tangent = ws.state();  // the columns that cost no sweep
  const PoseResult tip_before = tipPose(system, ws, 0);
  addActuationTangent(system, spec.solver, ws, with_tangent);
  // The workspace still describes the solve.
  EXPECT_EQ((tipPose(system, ws, 0).position_mm - tip_before.position_mm).norm(), 0.0);
  EXPECT_EQ((ws.state().unknowns - plain.unknowns).norm(), 0.0);
  if (system.unknownCount() == 0) {
    EXPECT_FALSE(with_tangent.hasTangent());
    return;
  }
  ASSERT_TRUE(with_tangent.hasTangent());
  EXPECT_EQ(with_tangent.actuation.size(), q.size());

  TipJacobianOptions request;
  request.compliance = false;
  const TipJacobian reference = tipJacobian(system, q, spec.solver, ws, request);
  const double scale = reference.unknowns_per_actuation.cwiseAbs().maxCoeff();
  // Forward differences against central ones: first-order agreement.
  EXPECT_LE((with_tangent.unknowns_per_actuation - reference.unknowns_per_actuation).cwiseAbs().maxCoeff(),
            1e-3 * scale);

  std::vector<Actuation> q1 = shorter(q, 1.0);
  q1[0].rotation_rad += 0.01;
  q1.back().curvature_per_mm *= 1.01;
  ASSERT_FALSE(system.checkActuation(q1).has_value());
  const SolveSummary from_plain = solve(system, q1, spec.solver, ws, &plain);
  ASSERT_TRUE(from_plain.converged) << from_plain.briefReport();
  const Solution plain_answer = extractSolution(system, q1, spec.solver, ws, 0);
  const SolveSummary predicted = solve(system, q1, spec.solver, ws, &with_tangent);
  ASSERT_TRUE(predicted.converged) << predicted.briefReport();
  EXPECT_TRUE(predicted.warm_started);
  const Solution predicted_answer = extractSolution(system, q1, spec.solver, ws, 0);
  std::cout << GetParam() << ": warm " << from_plain.iterations << " it plain, " << predicted.iterations
            << " it from the tangent's prediction\n";
  EXPECT_LE(predicted.iterations, from_plain.iterations);
  EXPECT_LE((predicted_answer.robots[0].tip.position_mm - plain_answer.robots[0].tip.position_mm).norm(),
            1e-5);

  // Workspace::state()'s tangent: the whole tangent's rotation columns, and
  // its insertion columns where the step layout keeps (forward differences
  // of the same sweep: within the differences' first-order error), the knob
  // columns zero; a warm start from it after the insertion and rotation
  // moves alone lands on the same equilibrium in no more iterations.
  ASSERT_TRUE(with_motion_tangent.hasTangent());
  const Eigen::MatrixXd& motion = with_motion_tangent.unknowns_per_actuation;
  ASSERT_EQ(motion.cols(), with_tangent.unknowns_per_actuation.cols());
  for (size_t i = 0; i < q.size(); ++i) {
    const Eigen::VectorXd rotation = with_tangent.unknowns_per_actuation.col(3 * i + 1);
    EXPECT_LE((motion.col(3 * i + 1) - rotation).cwiseAbs().maxCoeff(),
              1e-2 * rotation.cwiseAbs().maxCoeff() + 1e-9)
        << "robot " << i << " rotation";
    const Eigen::VectorXd insertion = with_tangent.unknowns_per_actuation.col(3 * i);
    if (motion.col(3 * i).norm() > 0.0) {
      EXPECT_LE((motion.col(3 * i) - insertion).cwiseAbs().maxCoeff(),
                1e-2 * insertion.cwiseAbs().maxCoeff() + 1e-9)
          << "robot " << i << " insertion";
    }
    EXPECT_EQ(motion.col(3 * i + 2).norm(), 0.0) << "robot " << i << " knob";
  }
  std::vector<Actuation> q2 = shorter(q, 1.0);
  q2[0].rotation_rad += 0.01;
  const SolveSummary q2_plain = solve(system, q2, spec.solver, ws, &plain);
  ASSERT_TRUE(q2_plain.converged);
  const Solution q2_plain_answer = extractSolution(system, q2, spec.solver, ws, 0);
  const SolveSummary q2_motion = solve(system, q2, spec.solver, ws, &with_motion_tangent);
  ASSERT_TRUE(q2_motion.converged);
  std::cout << GetParam() << ": insertion and rotation move, warm " << q2_plain.iterations << " it plain, "
            << q2_motion.iterations << " it from Workspace::state()'s tangent\n";
  EXPECT_LE(q2_motion.iterations, q2_plain.iterations);
  EXPECT_LE((extractSolution(system, q2, spec.solver, ws, 0).robots[0].tip.position_mm -
             q2_plain_answer.robots[0].tip.position_mm)
                .norm(),
            1e-5);

  // A state saved anew carries no tangent (it would belong to another
  // point); a tangent of the wrong shape is ignored, not trusted.
  SolverState resaved = with_tangent;
  ws.saveState(resaved);
  EXPECT_FALSE(resaved.hasTangent());
  SolverState broken = with_tangent;
  broken.unknowns_per_actuation.conservativeResize(Eigen::NoChange, 1);
  const SolveSummary from_broken = solve(system, q1, spec.solver, ws, &broken);
  ASSERT_TRUE(from_broken.converged);
  EXPECT_EQ(from_broken.iterations, from_plain.iterations);
}

INSTANTIATE_TEST_SUITE_P(SolverBehaviour, WarmStart, kEveryCaseInTestData, ccr::test::caseTestName);

class CoarsePath : public ::testing::TestWithParam<const char*> {};

/// The assembly path followed on a grid 1x, 2x, 4x and 8x coarser than the
/// answer's, then polished, ends on one and the same equilibrium: the coarse
/// grid only has to keep the path on its branch.
TEST_P(CoarsePath, EndsOnTheFullGridPathsEquilibrium) {
  CaseSpec spec = loadCase(GetParam());
  // Far below the default tolerance (which leaves ~1e-6 mm between two
  // converged answers), so that 1e-7 mm tells one equilibrium from another.
  spec.solver.tolerance = 1e-10;
  const System system = System::build(spec);
  const std::vector<Actuation> q = system.nominalActuation();
  SolveOptions full = spec.solver;
  full.path_step_coarsening = 1.0;
  Workspace ws(system);
  const SolveSummary reference = solve(system, q, full, ws);
  ASSERT_TRUE(reference.converged) << reference.briefReport();
  const Solution expected = extractSolution(system, q, full, ws, 0);
  for (double coarsening : {2.0, 4.0, 8.0}) {
    SolveOptions options = spec.solver;
    options.path_step_coarsening = coarsening;
    const SolveSummary s = solve(system, q, options, ws);
    ASSERT_TRUE(s.converged) << coarsening << ": " << s.briefReport();
    EXPECT_EQ(s.branch_ambiguous, reference.branch_ambiguous);
    const Solution got = extractSolution(system, q, options, ws, 0);
    for (size_t i = 0; i < got.robots.size(); ++i)
      EXPECT_LT((got.robots[i].tip.position_mm - expected.robots[i].tip.position_mm).norm(), 1e-7)
          << "coarsening " << coarsening << ", robot " << i;
    for (size_t c = 0; c < got.couplings.size(); ++c)
      EXPECT_LT((got.couplings[c].force_n - expected.couplings[c].force_n).norm(), 1e-8);
  }
}

INSTANTIATE_TEST_SUITE_P(SolverBehaviour, CoarsePath, kEveryCaseInTestData, ccr::test::caseTestName);

/// The adaptive assembly path against a path of 512 equal steps on the full
/// grid, on actuations of the paper pair where it used to end elsewhere:
/// random draws (insertions 60-140 / 20-80 mm, rotations within 0.5 rad,
/// knob curvatures within 0.035 /mm) on which large path steps jumped to
/// another branch unflagged (a sign change of det J hidden by a complex pair
/// meeting on the real axis in the same step), or flagged a crossing that
/// the fine path passes without one (an imperfect pitchfork).
TEST(SolverBehaviour, AdaptivePathEndsWhereAFineEqualStepPathEnds) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  const std::vector<std::vector<Actuation>> hard = {
      {{93.630070783167284, 0.26243658821854621, 0.0031434287332476477},
       {69.533012547425145, -0.088969286561086769, 0.0054365910449406547}},
      {{75.613519177492634, 0.043901989260689334, 0.010178387555684612},
       {67.221196955573575, -0.080354009866798859, 0.030432549653451591}},
      {{70.475663206257934, -0.034556184369732235, -0.024916468041084765},
       {56.075891381689296, 0.0042685022495255742, 0.027915928718965966}},
      {{125.65599625578194, -0.26631341394326752, -0.0053608797847004459},
       {76.613411180217497, 0.08549895051613543, 0.023806781345858338}},
      {{65.578868565741303, 0.3880484209984506, 0.01731709452744128},
       {40.070777315157549, -0.058793767958498999, 0.021593409614683704}},
  };
  const SolveOptions fine = referencePathOptions(spec.solver);
  Workspace ws(system);
  for (size_t k = 0; k < hard.size(); ++k) {
    SCOPED_TRACE("actuation " + std::to_string(k));
    const SolveSummary reference = solve(system, hard[k], fine, ws);
    ASSERT_TRUE(reference.converged) << reference.briefReport();
    ASSERT_FALSE(reference.branch_ambiguous) << reference.briefReport();
    const Vec3 expected = tipPose(system, ws, 0).position_mm;
    const SolveSummary s = solve(system, hard[k], spec.solver, ws);
    ASSERT_TRUE(s.converged) << s.briefReport();
    EXPECT_FALSE(s.branch_ambiguous) << s.briefReport();
    // Equilibria apart are millimetres apart; two converged answers at the
    // default tolerance, micrometre fractions.
    EXPECT_LT((tipPose(system, ws, 0).position_mm - expected).norm(), 1e-4) << s.briefReport();
  }
  // A draw whose path turns sharply near t = 0.7: a step of 0.25 went past
  // the turn with a small correction onto a neighbouring branch, unflagged,
  // until the check of the exact tangent against the predicted one came in.
  // The adaptive path still ends elsewhere there, but it says so.
  const std::vector<Actuation> sharp_turn = {
      {61.124465663926969, -0.0043171435599241859, -0.0053657397686393202},
      {67.965563966046759, 0.20087796498659727, -0.032690325776658209}};
  const SolveSummary reference = solve(system, sharp_turn, fine, ws);
  ASSERT_TRUE(reference.converged) << reference.briefReport();
  const Vec3 expected = tipPose(system, ws, 0).position_mm;
  const SolveSummary s = solve(system, sharp_turn, spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  const bool same = (tipPose(system, ws, 0).position_mm - expected).norm() < 1e-4;
  EXPECT_TRUE(same || s.branch_ambiguous) << s.briefReport();

  // A draw whose assembly path meets a fold near t = 0.441: the fine path
  // stops there (no solution beyond it on its branch, and the snap's LM
  // does not close). The adaptive path used to step past it onto another
  // branch with the same count of negative eigenvalues, unflagged; the
  // trapezoidal check of the step's move against its end tangents sees the
  // jump, and at the smallest step it is a snap-through: flagged.
  const std::vector<Actuation> past_a_fold = {
      {106.73570855156149, -0.35507950956119316, -0.014149030599208655},
      {23.532231601394511, 0.21185955344805685, 0.030825315903931241}};
  // (A cold solve whose path fails goes on by other ways; the
  // fine path's own answer then comes from one of them, flagged.)
  const SolveSummary fine_at_fold = solve(system, past_a_fold, fine, ws);
  EXPECT_TRUE(!fine_at_fold.converged ||
              (fine_at_fold.path_outcome != PathOutcome::kRegular && fine_at_fold.branch_ambiguous))
      << fine_at_fold.briefReport();
  const SolveSummary at_fold = solve(system, past_a_fold, spec.solver, ws);
  EXPECT_TRUE(!at_fold.converged || at_fold.branch_ambiguous) << at_fold.briefReport();
}

/// Planning along a trajectory: 1 mm insertion steps, each warm-started
/// from the previous one, never jump branches, and the last one equals a
/// warm chain's cold counterpart when that is on the same branch.
TEST(SolverBehaviour, WarmStartsAlongATrajectory) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  Vec3 tip = extractSolution(system, q, spec.solver, ws, 0).robots[0].tip.position_mm;
  const int steps = sanitizerBuild() ? 4 : 12;
  for (int k = 0; k < steps; ++k) {
    const SolverState state = ws.state();
    q = shorter(q, 1.0);
    const SolveSummary s = solve(system, q, spec.solver, ws, &state);
    ASSERT_TRUE(s.converged) << "step " << k << ": " << s.briefReport();
    EXPECT_TRUE(s.warm_started);
    EXPECT_LE(s.iterations, 10) << "step " << k;
    const Vec3 next = extractSolution(system, q, spec.solver, ws, 0).robots[0].tip.position_mm;
    EXPECT_LT((next - tip).norm(), 2.0) << "step " << k;
    tip = next;
  }
  // A cold solve at the end of the chain, if it is on the same branch (it
  // need not be: the path from the free robots is another route), agrees.
  const Solution cold = solveCase([&] {
    CaseSpec c = spec;
    for (size_t i = 0; i < q.size(); ++i) c.robots[i].actuation = q[i];
    return c;
  }());
  const double gap = (cold.robots[0].tip.position_mm - tip).norm();
  std::cout << "after " << steps << " warm steps: cold solve " << gap << " mm away\n";
  if (gap < 2.0) {
    EXPECT_LE(gap, 1e-6);
  }
}

// -------------------------------------------------------- non-convergence

TEST(SolverBehaviour, IterationCapIsReportedAsNotConverged) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  SolveOptions options = spec.solver;
  options.max_iterations = 1;
  options.initial_wrench = {InitialWrench{Vec3(1.0, -1.0, 1.0), Vec3(10.0, -50.0, 5.0)}};
  const SolveSummary s = solve(system, q, options, ws);
  EXPECT_FALSE(s.converged);
  EXPECT_NE(s.termination, Termination::kConverged);
  EXPECT_EQ(s.termination, Termination::kMaxIterations);
  EXPECT_EQ(s.iterations, 1);
  EXPECT_GT(s.residual_dimensionless, options.tolerance);
  EXPECT_GT(s.residual_position_mm, 1.0);  // the robots are visibly apart
  const Solution sol = extractSolution(system, q, options, ws, 0);
  EXPECT_FALSE(sol.summary.converged);
  EXPECT_GT(sol.summary.residual_dimensionless, options.tolerance);
  std::cout << "capped: " << s.briefReport() << "\n";
}

/// An absurd guess whose very first sweep overflows (bending of radians per
/// step) is pulled towards zero until the rods can be integrated; LM then
/// runs from there and ends in a reported state with a finite residual.
TEST(SolverBehaviour, OverflowingGuessIsPulledBackAndReported) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  SolveOptions options = spec.solver;
  options.initial_wrench = {InitialWrench{Vec3(100.0, 0.0, -100.0), Vec3(0.0, 5000.0, 0.0)}};
  const SolveSummary s = solve(system, q, options, ws);
  EXPECT_NE(s.termination, Termination::kNonFinite) << s.briefReport();
  EXPECT_TRUE(std::isfinite(s.residual_dimensionless));
  EXPECT_EQ(s.converged, s.residual_dimensionless <= options.tolerance) << s.briefReport();
  std::cout << "from an overflowing guess: " << s.briefReport() << "\n";
  // The workspace is still usable: a cold solve afterwards is the normal one.
  const SolveSummary cold = solve(system, q, spec.solver, ws);
  ASSERT_TRUE(cold.converged);
  EXPECT_LE((extractSolution(system, q, spec.solver, ws, 0).robots[0].tip.position_mm - kAssembledTip).norm(),
            1e-3);
}

// ------------------------------------------------------------ bifurcation

/// A straight cantilever under a compressive WORLD tip force f * P_cr along
/// -d3, P_cr = pi^2 EI_min / (4 L^2) (Euler, clamped-free), EI1 = EI_min
/// and EI2 = ratio * EI_min. Along the assembly path the load is t f P_cr,
/// so the path meets the buckling point at t = 1/f: the Jacobian of the
/// world-load residual turns singular there (its weak-axis entry is
/// cos(kL), k^2 = t f P_cr / EI1) and the straight branch carries on past
/// it, unstable. With ratio < f the strong axis buckles on the path too, at
/// t = ratio/f.
CaseSpec compressedColumn(double factor, double ratio) {
  const double L = 100.0, ei_min = 400.0;
  const double p_cr = M_PI * M_PI * ei_min / (4.0 * L * L);
  CaseSpec spec;
  RobotSpec robot;
  robot.name = "column";
  SegmentSpec s;
  s.name = "body";
  s.length_mm = L;
  s.ei1_nmm2 = ei_min;
  s.ei2_nmm2 = ratio * ei_min;
  s.gj_nmm2 = 300.0;
  robot.segments = {s};
  robot.actuation.insertion_mm = L;
  spec.robots = {robot};
  LoadSpec load;
  load.at.robot = "column";
  load.at.segment_end = "tip";
  load.force_n = Vec3(0.0, 0.0, -factor * p_cr);
  load.frame = LoadFrame::kWorld;
  spec.loads = {load};
  return spec;
}

class Buckling : public ::testing::TestWithParam<double> {};

/// 1.5 P_cr: the path crosses the buckling point at t = 2/3 (for the nearly
/// isotropic section both axes buckle, at t = 0.667 and 0.70, within one
/// would-be path step, where the sign of det J alone sees nothing).
TEST_P(Buckling, SupercriticalLoadIsFlaggedAmbiguous) {
  const double factor = 1.5, t_critical = 1.0 / factor;
  const CaseSpec spec = compressedColumn(factor, GetParam());
  const Solution sol = solveCase(spec);
  std::cout << "EI2/EI1 " << GetParam() << ", 1.5 P_cr: " << sol.summary.briefReport()
            << ", branch_ambiguous " << sol.summary.branch_ambiguous
            << " at t = " << sol.summary.ambiguous_at_t << ", tip "
            << sol.robots[0].tip.position_mm.transpose() << "\n";
  EXPECT_TRUE(sol.summary.branch_ambiguous);
  EXPECT_NEAR(sol.summary.ambiguous_at_t, t_critical, 0.1);
}

/// 0.5 P_cr: no singular point on the path; the straight column is the
/// (stable) answer.
TEST_P(Buckling, SubcriticalLoadIsNotAmbiguous) {
  const CaseSpec spec = compressedColumn(0.5, GetParam());
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  EXPECT_FALSE(sol.summary.branch_ambiguous);
  EXPECT_LE((sol.robots[0].tip.position_mm - Vec3(0.0, 0.0, 100.0)).norm(), 1e-9);
  // The load residual converges to the tolerance times the SND force scale
  // (0.02 N here).
  EXPECT_LE((sol.robots[0].base_force_n - spec.loads[0].force_n).norm(), spec.solver.tolerance * 0.02);
}

// 1.05: "slightly" anisotropic, both axes buckle on the path; 2.0: only the weak one does.
INSTANTIATE_TEST_SUITE_P(SolverBehaviour, Buckling, ::testing::Values(1.05, 2.0),
                         [](const ::testing::TestParamInfo<double>& info) {
                           return info.param < 1.5 ? std::string("nearly_isotropic")
                                                   : std::string("anisotropic");
                         });

// ------------------------------------------------------------------ heap

/// A solve and the heap allocations it made (counted only around the call).
template <class Call>
std::pair<SolveSummary, long> countingAllocations(Call&& call) {
  g_allocations.store(0);
  g_counting.store(true);
  const SolveSummary s = call();
  g_counting.store(false);
  return {s, g_allocations.load()};
}

/// solve() allocates nothing once the workspace has seen the options: the
/// cold path, a warm start and plain LM, each measured on its second call.
class NoAllocation : public ::testing::TestWithParam<const char*> {};

TEST_P(NoAllocation, RepeatedSolvesDoNotTouchTheHeap) {
  const CaseSpec spec = loadCase(GetParam());
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  const std::vector<Actuation> q1 = shorter(q, 1.0);
  SolveOptions plain = spec.solver;
  plain.initial_wrench.assign(spec.couplings.size(), InitialWrench{});
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const SolverState state = ws.state();
  SolverState with_tangent = state;
  addActuationTangent(system, spec.solver, ws, with_tangent);

  auto measure = [&](const char* label, auto&& call) {
    call();  // warm-up: sizes every buffer
    const auto [s, count] = countingAllocations(call);
    std::cout << GetParam() << ", " << label << ": " << count << " allocations ("
              << (
#ifdef CCR_TEST_COUNTS_MALLOC
                     "operator new and malloc"
#else
                     "operator new only"
#endif
                     )
              << "), " << s.briefReport() << "\n";
    EXPECT_TRUE(s.converged) << label;
    EXPECT_EQ(count, 0) << label;
  };
  measure("cold path", [&] { return solve(system, q, spec.solver, ws); });
  measure("warm start", [&] { return solve(system, q1, spec.solver, ws, &state); });
  measure("warm start with tangent", [&] { return solve(system, q1, spec.solver, ws, &with_tangent); });
  if (!spec.couplings.empty()) measure("plain LM", [&] { return solve(system, q, plain, ws); });
}

/// The fallbacks of a cold solve whose documented path fails (a
/// revolute draw of the path study that ends FOLD_FOLLOWED, one that ends
/// ALTERNATE_PATH, one RESTART) allocate nothing either once the workspace
/// has seen the options.
TEST(SolverBehaviour, ColdFallbacksDoNotTouchTheHeap) {
  for (const int index : {17, 13, 11}) {
    const CaseSpec spec = study::drawCase(study::DrawKind::kRevolute, 7, index);
    const System system = System::build(spec);
    Workspace ws(system);
    const std::vector<Actuation> q = system.nominalActuation();
    const SolveSummary first = solve(system, q, spec.solver, ws);
    ASSERT_TRUE(first.converged) << first.briefReport();
    ASSERT_NE(first.path_outcome, PathOutcome::kRegular);
    const auto [s, count] = countingAllocations([&] { return solve(system, q, spec.solver, ws); });
    EXPECT_TRUE(s.converged);
    EXPECT_EQ(s.path_outcome, first.path_outcome);
    EXPECT_EQ(count, 0) << "revolute draw " << index << ": " << s.briefReport();
  }
  // The actuation line from the middle of the limits (ColdFallback.
  // TheActuationLineAnswersWhereEveryPathInTFails): both insertions at 0.
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = {{0.0, -2.0943951023931953, 0.0}, {0.0, 1.0471975511965974, 0.0}};
  ASSERT_EQ(solve(system, q, spec.solver, ws).path_outcome, PathOutcome::kAlternatePath);
  const auto [s, count] = countingAllocations([&] { return solve(system, q, spec.solver, ws); });
  EXPECT_TRUE(s.converged);
  EXPECT_EQ(count, 0) << "the actuation line: " << s.briefReport();
}

INSTANTIATE_TEST_SUITE_P(SolverBehaviour, NoAllocation,
                         ::testing::Values("paper-supportive", "public-revolute-3d", "public-single-loaded",
                                           "public-comanip"),
                         ccr::test::caseTestName);

/// `copies` paper pairs side by side in one system, 150 mm apart, the
/// operative of pair i turned by 0.05 i rad: independent closed chains, so
/// each pair's answer is the one it has alone.
CaseSpec paperPairs(int copies) {
  const CaseSpec one = loadCase("paper-supportive");
  CaseSpec many = one;
  many.robots.clear();
  many.couplings.clear();
  for (int i = 0; i < copies; ++i) {
    const std::string suffix = "_" + std::to_string(i);
    for (size_t r = 0; r < one.robots.size(); ++r) {
      RobotSpec robot = one.robots[r];
      robot.name += suffix;
      robot.base.position_mm.y() += 150.0 * i;
      if (r == 0) robot.actuation.rotation_rad += 0.05 * i;  // the operative
      many.robots.push_back(robot);
    }
    for (CouplingSpec coupling : one.couplings) {
      coupling.a.robot += suffix;
      coupling.b.robot += suffix;
      many.couplings.push_back(coupling);
    }
  }
  return many;
}

/// Eleven pairs: 66 unknowns, past the 64 the spectrum routine once held
/// (beyond it the path called Eigen's general eigensolver, which
/// allocates). The cold path still allocates nothing, and every pair lands
/// where it lands alone.
TEST(SolverBehaviour, ElevenPairsSolveTogetherAsAloneWithoutTheHeap) {
  constexpr int kPairs = 11;
  const CaseSpec spec = paperPairs(kPairs);
  const System system = System::build(spec);
  ASSERT_EQ(system.unknownCount(), 6 * kPairs);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);  // sizes every buffer
  const auto [summary, allocations] = countingAllocations([&] { return solve(system, q, spec.solver, ws); });
  EXPECT_EQ(allocations, 0);
  ASSERT_TRUE(summary.converged) << summary.briefReport();
  EXPECT_FALSE(summary.branch_ambiguous);
  const Solution together = extractSolution(system, q, spec.solver, ws, /*shape_points=*/0);

  const CaseSpec one = loadCase("paper-supportive");
  for (int i = 0; i < kPairs; ++i) {
    CaseSpec alone = one;
    alone.robots[0].actuation.rotation_rad += 0.05 * i;
    const Solution sol = solveCase(alone);
    ASSERT_TRUE(sol.summary.converged) << "pair " << i;
    for (int r = 0; r < 2; ++r) {
      const Vec3 offset(0.0, 150.0 * i, 0.0);
      EXPECT_LE((together.robots[2 * i + r].tip.position_mm - offset - sol.robots[r].tip.position_mm).norm(),
                1e-6)
          << "pair " << i << ", robot " << r;
    }
  }
  // Pair 0 is the paper case itself.
  EXPECT_LE((together.robots[0].tip.position_mm - kAssembledTip).norm(), 1e-3);
}

/// The counter itself works (else the test above proves nothing).
TEST(SolverBehaviour, AllocationCounterCounts) {
  g_allocations.store(0);
  g_counting.store(true);
  std::vector<double>* v = new std::vector<double>(100);
#ifdef CCR_TEST_COUNTS_MALLOC
  void* raw = std::malloc(64);
#endif
  g_counting.store(false);
  const long count = g_allocations.load();
  delete v;
#ifdef CCR_TEST_COUNTS_MALLOC
  std::free(raw);
  EXPECT_EQ(count, 3);
#else
  EXPECT_EQ(count, 2);
#endif
}

// ---------------------------------------------------------- bad actuation

TEST(SolverBehaviour, CheckActuationNamesTheField) {
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  std::vector<Actuation> q = system.nominalActuation();
  EXPECT_FALSE(system.checkActuation(q).has_value());

  std::vector<Actuation> bad = q;
  bad[0].insertion_mm = -5.0;
  auto error = system.checkActuation(bad);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "robots[0].actuation.insertion_mm");
  EXPECT_NE(error->reason.find("-5"), std::string::npos) << error->reason;

  bad = q;
  bad[1].rotation_rad = std::nan("");
  error = system.checkActuation(bad);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "robots[1].actuation.rotation_rad");

  bad = q;
  bad[0].rotation_rad = std::nan("");
  error = system.checkActuation(bad);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "robots[0].actuation.rotation_rad");

  bad = q;
  bad[1].insertion_mm = 1000.5;  // beyond the 1000 mm shaft
  error = system.checkActuation(bad);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "robots[1].actuation.insertion_mm");

  bad = q;
  bad[0].curvature_per_mm = INFINITY;
  error = system.checkActuation(bad);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "robots[0].actuation.curvature_per_mm");

  bad = q;
  bad.pop_back();
  EXPECT_TRUE(system.checkActuation(bad).has_value());

  // The boundaries are valid.
  bad = q;
  bad[0].insertion_mm = 0.0;
  bad[1].insertion_mm = 1000.0;
  EXPECT_FALSE(system.checkActuation(bad).has_value());
}

}  // namespace
}  // namespace ccr
