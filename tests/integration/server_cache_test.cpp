// ccrd's answers do not depend on its warm-start cache.
// Two real ccrd processes on 127.0.0.1, one with the cache and one without
// (--cache-max-entries 0), are asked the same solves along seeded random
// walks of the actuation (up to 4 mm per insertion per step, as a planner
// asks): the paper pair and an AXIAL_REVOLUTE pair of the path study. Every
// Solve and Jacobian answer must be the same equilibrium to 1e-6 mm. A
// SolveStream, by contrast, follows the history it is given, and says so.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <regex>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr_client.hpp"
#include "server_harness.hpp"
#include "study/study_draws.hpp"

namespace ccr::test {
namespace {

/// A random walk from the case's actuation: per step each insertion moves by
/// up to 4 mm, each rotation by up to 0.04 rad, each knob by up to 0.002 /mm,
/// kept inside the study's ranges.
std::vector<std::vector<Actuation>> randomWalk(const CaseSpec& spec, int steps, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<Actuation> q;
  for (const RobotSpec& r : spec.robots) q.push_back(r.actuation);
  std::vector<std::vector<Actuation>> walk;
  for (int k = 0; k < steps; ++k) {
    for (size_t i = 0; i < q.size(); ++i) {
      const double lo = i == 0 ? 60.0 : 20.0, hi = i == 0 ? 140.0 : 80.0;
      q[i].insertion_mm = std::clamp(q[i].insertion_mm + 4.0 * unit(rng), lo, hi);
      q[i].rotation_rad = std::clamp(q[i].rotation_rad + 0.04 * unit(rng), -0.5, 0.5);
      q[i].curvature_per_mm = std::clamp(q[i].curvature_per_mm + 0.002 * unit(rng), -0.035, 0.035);
    }
    walk.push_back(q);
  }
  return walk;
}

double tipDistance(const v1::SolveResult& a, const v1::SolveResult& b) {
  double d2 = 0.0;
  for (int i = 0; i < 3; ++i) {
    const double d = a.robots(0).tip().position_mm(i) - b.robots(0).tip().position_mm(i);
    d2 += d * d;
  }
  return std::sqrt(d2);
}

/// Asks both servers every step of the walk; returns how many answers differ.
int differingAnswers(const Ccrd& cached, const Ccrd& uncached, const CaseSpec& spec,
                     const std::vector<std::vector<Actuation>>& walk, bool jacobians) {
  Client with_cache(cached.clientOptions()), without_cache(uncached.clientOptions());
  int differ = 0, warm = 0;
  // The walk, then its first tenth again: a question asked again is
  // answered from the cache's cold answer (warm, distance 0), the same.
  std::vector<size_t> order;
  for (size_t k = 0; k < walk.size(); ++k) order.push_back(k);
  for (size_t k = 0; k < walk.size() / 10; ++k) order.push_back(k);
  for (size_t step = 0; step < order.size(); ++step) {
    const size_t k = order[step];
    const bool again = step >= walk.size();
    CaseSpec at = spec;
    for (size_t i = 0; i < at.robots.size(); ++i) at.robots[i].actuation = walk[k][i];
    v1::SolveResult a, b;
    const bool jacobian_step = jacobians && k % 5 == 4 && !again;
    if (jacobian_step) {
      v1::JacobianRequest request;
      *request.mutable_problem() = caseToProto(at);
      v1::JacobianResult ja, jb;
      EXPECT_TRUE(with_cache.jacobian(request, &ja).ok());
      EXPECT_TRUE(without_cache.jacobian(request, &jb).ok());
      a = ja.solve();
      b = jb.solve();
      *a.mutable_warm_start() = ja.warm_start();
      *b.mutable_warm_start() = jb.warm_start();
      warm += ja.warm_start().warm_started();
    } else {
      EXPECT_TRUE(with_cache.solve(at, &a).ok());
      EXPECT_TRUE(without_cache.solve(at, &b).ok());
      warm += a.warm_start().warm_started();
    }
    EXPECT_FALSE(b.warm_start().warm_started()) << "the cache is off there";
    EXPECT_EQ(a.warm_start().mode(), "COLD_EQUIVALENT");
    const bool memoised = a.converged() && a.path_outcome() == "REGULAR" && !a.branch_ambiguous();
    if (again && memoised) {
      EXPECT_TRUE(a.warm_start().warm_started() && a.warm_start().distance() == 0.0)
          << "step " << k << " again";
    }
    EXPECT_EQ(a.converged(), b.converged()) << "step " << k;
    if (!a.converged() || !b.converged()) continue;
    const double d = tipDistance(a, b);
    if (d > 1e-6) {
      ++differ;
      ADD_FAILURE() << "step " << k << (jacobian_step ? " (Jacobian)" : "") << ": answers " << d
                    << " mm apart; cached " << (a.warm_start().warm_started() ? "warm" : "cold") << ", path "
                    << a.path_outcome() << " / " << b.path_outcome();
    }
  }
  std::cout << walk.size() << " steps: " << differ << " answers differ, " << warm
            << " answered from a warm start\n";
  return differ;
}

TEST_F(ServerTest, CachedAndUncachedServersGiveTheSameAnswersAlongRandomWalks) {
  Ccrd cached(dir_, {}, "cached");
  Ccrd uncached(dir_, {"--cache-max-entries", "0"}, "uncached");
  ASSERT_TRUE(cached.ok() && uncached.ok());
  const int steps = sanitizerBuild() ? 30 : 150;
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  // Walk 1 of the paper pair: a cache that seeded Solve from any neighbour
  // would answer some of its steps on another equilibrium (tens of mm off)
  // and others at a warm end of the same one (within the tolerance, not to
  // the bit); both count as differing.
  EXPECT_EQ(differingAnswers(cached, uncached, paper, randomWalk(paper, steps, 1), true), 0);
  const CaseSpec revolute = study::drawCase(study::DrawKind::kRevolute, 7, 0);
  EXPECT_EQ(differingAnswers(cached, uncached, revolute, randomWalk(revolute, steps, 23), true), 0);
  // The path study's other kinds: a WELD at an interior point, a
  // third robot, two robots holding a loaded object.
  unsigned seed = 31;
  for (const study::DrawKind kind :
       {study::DrawKind::kWeldInterior, study::DrawKind::kThreeRobots, study::DrawKind::kComanipulation}) {
    const CaseSpec draw = study::drawCase(kind, 7, 0);
    EXPECT_EQ(differingAnswers(cached, uncached, draw, randomWalk(draw, steps, seed++), true), 0);
  }
}

/// One ccrd, asked the paper case first (its System is built from that case)
/// and then two far actuations of the same description: each answer is what
/// `ccr solve` of a case at that actuation gives. Before the SND length scale
/// followed the solved actuation, the server solved every actuation at the
/// scale of the first case it had seen: at the first of these it found an
/// equilibrium where `ccr solve` ended NO_PROGRESS, at the second another
/// equilibrium, 119 mm away.
TEST_F(ServerTest, AnswersAreCcrSolvesWhicheverCaseOfTheDescriptionCameFirst) {
  Ccrd server(dir_, {}, "first-case");
  ASSERT_TRUE(server.ok());
  Client client(server.clientOptions());
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  v1::SolveResult first;
  ASSERT_TRUE(client.solve(paper, &first).ok());
  ASSERT_TRUE(first.converged());
  const std::vector<std::vector<Actuation>> far = {
      {{1.1104, 1.5867, -0.0267}, {93.1638, -3.0696, 0.0086}},
      {{30.7516, 0.1668, 0.0174}, {199.4087, 2.9103, -0.0127}},
  };
  for (const std::vector<Actuation>& q : far) {
    CaseSpec at = paper;
    for (size_t i = 0; i < at.robots.size(); ++i) at.robots[i].actuation = q[i];
    const Solution in_process = solveCase(at);
    v1::SolveResult served;
    ASSERT_TRUE(client.solve(at, &served).ok());
    EXPECT_FALSE(served.warm_start().warm_started());
    ASSERT_EQ(served.converged(), in_process.summary.converged) << in_process.summary.briefReport();
    EXPECT_EQ(served.path_outcome(), pathOutcomeName(in_process.summary.path_outcome));
    for (int r = 0; r < 2; ++r)
      for (int k = 0; k < 3; ++k)
        EXPECT_NEAR(served.robots(r).tip().position_mm(k), in_process.robots[r].tip.position_mm(k), 1e-9);
  }
}

/// IK through both servers after a walk filled one cache: the same answer
/// (the start is the cold solve's on both, and an answer must be one a cold
/// solve reproduces), within the IK's position tolerance.
TEST_F(ServerTest, IkAnswersDoNotDependOnTheCache) {
  Ccrd cached(dir_, {}, "cached");
  Ccrd uncached(dir_, {"--cache-max-entries", "0"}, "uncached");
  ASSERT_TRUE(cached.ok() && uncached.ok());
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  const auto walk = randomWalk(paper, sanitizerBuild() ? 10 : 40, 1);
  differingAnswers(cached, uncached, paper, walk, false);  // fills the cache
  Client with_cache(cached.clientOptions()), without_cache(uncached.clientOptions());
  for (size_t k = 0; k + 5 < walk.size(); k += sanitizerBuild() ? 5 : 10) {
    CaseSpec start = paper;
    for (size_t i = 0; i < start.robots.size(); ++i) start.robots[i].actuation = walk[k][i];
    v1::SolveResult there;
    CaseSpec at_target = paper;
    for (size_t i = 0; i < at_target.robots.size(); ++i) at_target.robots[i].actuation = walk[k + 5][i];
    ASSERT_TRUE(without_cache.solve(at_target, &there).ok());
    v1::IkRequest request;
    *request.mutable_problem() = caseToProto(start);
    for (int i = 0; i < 3; ++i) request.add_target_position_mm(there.robots(0).tip().position_mm(i));
    request.set_seed_samples(0);
    v1::IkResult a, b;
    ASSERT_TRUE(with_cache.inverseKinematics(request, &a).ok());
    ASSERT_TRUE(without_cache.inverseKinematics(request, &b).ok());
    EXPECT_EQ(a.converged(), b.converged()) << "walk step " << k;
    double d2 = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double d = a.tip().position_mm(i) - b.tip().position_mm(i);
      d2 += d * d;
    }
    EXPECT_LT(std::sqrt(d2), 2e-4) << "walk step " << k << ": " << a.termination() << " / "
                                   << b.termination();
  }
}

/// A SolveStream follows the stream's own history through the cache, and
/// says so; the same questions as Solve calls say they are cold-equivalent.
TEST_F(ServerTest, SolveStreamSaysItFollowsHistory) {
  Ccrd server(dir_, {}, "cached");
  ASSERT_TRUE(server.ok());
  Client client(server.clientOptions());
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  const auto walk = randomWalk(paper, 8, 5);
  auto stream = client.openStream();
  int warm = 0;
  for (const std::vector<Actuation>& q : walk) {
    CaseSpec at = paper;
    for (size_t i = 0; i < q.size(); ++i) at.robots[i].actuation = q[i];
    v1::SolveResult streamed, single;
    ASSERT_TRUE(stream->solve(caseToProto(at), &streamed));
    EXPECT_EQ(streamed.warm_start().mode(), "FOLLOW_HISTORY");
    warm += streamed.warm_start().warm_started();
    ASSERT_TRUE(client.solve(at, &single).ok());
    EXPECT_EQ(single.warm_start().mode(), "COLD_EQUIVALENT");
  }
  EXPECT_TRUE(stream->finish().ok());
  EXPECT_GT(warm, 0) << "a stream's later solves start from its history";
}

/// The value of an unlabelled Prometheus counter in a /metrics page.
double counterValue(const std::string& metrics, const std::string& name) {
  std::smatch match;
  return std::regex_search(metrics, match, std::regex("\n" + name + " ([0-9.eE+-]+)")) ? std::stod(match[1])
                                                                                       : -1.0;
}

/// A stream's messages near a cached answer are answered on gRPC's own
/// thread by the warm solve, the rest on the pool (its first message, a
/// jump out of warm reach): either way the answer is the equilibrium the
/// library finds there, the WarmStart says which start it took, and the
/// cache counts one lookup per message (a hit per warm answer).
TEST_F(ServerTest, SolveStreamAnswersWarmNearItsHistoryAndColdAfterAJump) {
  Ccrd server(dir_, {"--metrics-listen", "127.0.0.1:0"}, "cached");
  ASSERT_TRUE(server.ok());
  Client client(server.clientOptions());
  const CaseSpec paper = loadCaseFile(dataFile("paper-supportive.json"));
  // 0.5 mm steps of the operative insertion (warm reach: 2% of the range),
  // then a jump of 60 mm, then small steps again.
  std::vector<double> insertions;
  for (int k = 0; k < 6; ++k) insertions.push_back(paper.robots[0].actuation.insertion_mm + 0.5 * k);
  insertions.push_back(insertions.back() - 60.0);
  for (int k = 1; k < 4; ++k) insertions.push_back(insertions[6] + 0.5 * k);
  auto stream = client.openStream();
  int warm = 0;
  for (size_t k = 0; k < insertions.size(); ++k) {
    CaseSpec at = paper;
    at.robots[0].actuation.insertion_mm = insertions[k];
    v1::SolveResult streamed;
    ASSERT_TRUE(stream->solve(caseToProto(at), &streamed)) << "message " << k;
    const bool expect_warm = k != 0 && k != 6;
    EXPECT_EQ(streamed.warm_start().warm_started(), expect_warm) << "message " << k;
    EXPECT_FALSE(streamed.warm_start().cold_fallback()) << "message " << k;
    EXPECT_EQ(streamed.warm_start().mode(), "FOLLOW_HISTORY");
    warm += streamed.warm_start().warm_started();
    // The paper pair has one equilibrium here: the library's cold solve.
    expectSameEquilibrium(librarySolve(at).result, streamed, 1e-6, "message " + std::to_string(k));
  }
  EXPECT_TRUE(stream->finish().ok());
  const std::string metrics = httpGet(server.metricsPort(), "/metrics");
  EXPECT_EQ(counterValue(metrics, "ccrd_cache_hits_total"), warm) << metrics;
  EXPECT_EQ(counterValue(metrics, "ccrd_cache_misses_total"), 2) << metrics;
}

}  // namespace
}  // namespace ccr::test
