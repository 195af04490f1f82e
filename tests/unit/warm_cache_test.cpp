// The warm-start cache of ccrd on its own (server/cache/warm_cache.hpp): nearest
// neighbour within reach, converged solutions only, the store threshold, LRU
// by entries and bytes, per-system isolation, persistence (round trip,
// recency order, corrupt / truncated / foreign / missing files, files of an
// earlier binary format or a later version), and concurrent use.
#include "cache/warm_cache.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>
#include <vector>

#include "warm_cache_file.pb.h"

namespace {

namespace fs = std::filesystem;
using ccr::SolverState;
using ccr::SolveSummary;
using ccr::server::WarmCache;
using ccr::server::WarmCacheOptions;

SolveSummary converged() {
  SolveSummary s;
  s.converged = true;
  return s;
}

/// A state whose unknowns say which one it is.
SolverState state(double tag, int n = 6, bool with_jacobian = true) {
  SolverState s;
  s.unknowns = Eigen::VectorXd::Constant(n, tag);
  if (with_jacobian) s.jacobian = Eigen::MatrixXd::Identity(n, n) * tag;
  s.length_scale_mm = 500.0;
  s.rigidity_scale_nmm2 = 900.0;
  return s;
}

WarmCacheOptions oneShard(size_t max_entries) {
  WarmCacheOptions o;
  o.shards = 1;
  o.max_entries = max_entries;
  o.max_distance = 0.1;
  o.min_store_distance = 1e-3;
  return o;
}

class WarmCacheFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("ccr_warm_cache_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  /// `s` stored, saved to a file and loaded into a new cache: what comes back
  /// (null, with a failure recorded, if any step fails).
  std::shared_ptr<const SolverState> roundTrip(const SolverState& s) {
    const std::string file = path("cache.bin");
    WarmCache cache(oneShard(10));
    EXPECT_TRUE(cache.store("sys", {0.1}, converged(), s, INFINITY));
    std::string error;
    EXPECT_TRUE(cache.save(file, &error)) << error;
    WarmCache loaded(oneShard(10));
    EXPECT_TRUE(loaded.load(file).loaded);
    const auto seed = loaded.nearest("sys", {0.1});
    EXPECT_TRUE(seed);
    return seed ? seed->state : nullptr;
  }
  fs::path dir_;
};

TEST(WarmCache, EmptyCacheMissesAndCountsIt) {
  WarmCache cache(oneShard(8));
  EXPECT_FALSE(cache.nearest("sys", {0.5, 0.5}));
  EXPECT_EQ(cache.stats().misses, 1u);
  EXPECT_EQ(cache.stats().hits, 0u);
}

TEST(WarmCache, FindsTheNearestWithinReachAndReportsTheDistance) {
  WarmCache cache(oneShard(8));
  ASSERT_TRUE(cache.store("sys", {0.10, 0.10}, converged(), state(1), INFINITY));
  ASSERT_TRUE(cache.store("sys", {0.20, 0.10}, converged(), state(2), INFINITY));
  auto seed = cache.nearest("sys", {0.18, 0.10});
  ASSERT_TRUE(seed);
  EXPECT_EQ(seed->state->unknowns[0], 2.0);
  EXPECT_NEAR(seed->distance, 0.02, 1e-12);
  EXPECT_EQ(seed->state->jacobian(0, 0), 2.0);  // the Jacobian travels with it
  // Beyond max_distance (0.1) of both: no seed.
  EXPECT_FALSE(cache.nearest("sys", {0.5, 0.5}));
  EXPECT_EQ(cache.stats().hits, 1u);
  EXPECT_EQ(cache.stats().misses, 1u);
}

TEST(WarmCache, StoresOnlyConvergedFiniteSolutions) {
  WarmCache cache(oneShard(8));
  SolveSummary failed;
  failed.converged = false;
  EXPECT_FALSE(cache.store("sys", {0.1}, failed, state(1), INFINITY));
  SolverState nan_state = state(1);
  nan_state.unknowns[2] = NAN;
  EXPECT_FALSE(cache.store("sys", {0.1}, converged(), nan_state, INFINITY));
  EXPECT_FALSE(cache.store("sys", {NAN}, converged(), state(1), INFINITY));
  EXPECT_FALSE(cache.store("sys", {0.1}, converged(), SolverState{}, INFINITY));
  EXPECT_EQ(cache.stats().entries, 0u);
  EXPECT_EQ(cache.stats().stores, 0u);
}

TEST(WarmCache, DoesNotStoreWithinTheMinimumStoreDistance) {
  WarmCache cache(oneShard(8));
  ASSERT_TRUE(cache.store("sys", {0.1, 0.1}, converged(), state(1), INFINITY));
  // Scanned by the cache itself...
  EXPECT_FALSE(cache.store("sys", {0.1005, 0.1}, converged(), state(2), INFINITY));
  // ...or told by the caller.
  EXPECT_FALSE(cache.store("sys", {0.3, 0.1}, converged(), state(2), 5e-4));
  EXPECT_TRUE(cache.store("sys", {0.102, 0.1}, converged(), state(3), INFINITY));
  EXPECT_EQ(cache.stats().entries, 2u);
}

TEST(WarmCache, SystemsAndKeyDimensionsAreSeparate) {
  WarmCache cache(oneShard(8));
  ASSERT_TRUE(cache.store("a", {0.1, 0.1}, converged(), state(1), INFINITY));
  EXPECT_FALSE(cache.nearest("b", {0.1, 0.1}));
  EXPECT_FALSE(cache.nearest("a", {0.1, 0.1, 0.1}));  // another layout is never a seed
  EXPECT_FALSE(cache.store("a", {0.5, 0.5, 0.5}, converged(), state(2), INFINITY));
  EXPECT_TRUE(cache.store("b", {0.1, 0.1}, converged(), state(3), INFINITY));
  EXPECT_EQ(cache.entriesOf("a"), 1u);
  EXPECT_EQ(cache.entriesOf("b"), 1u);
  EXPECT_EQ(cache.nearest("b", {0.1, 0.1})->state->unknowns[0], 3.0);
}

TEST(WarmCache, EvictsTheLeastRecentlyUsedPastTheEntryBound) {
  WarmCache cache(oneShard(3));
  ASSERT_TRUE(cache.store("sys", {0.1}, converged(), state(1), INFINITY));
  ASSERT_TRUE(cache.store("sys", {0.3}, converged(), state(2), INFINITY));
  ASSERT_TRUE(cache.store("sys", {0.5}, converged(), state(3), INFINITY));
  ASSERT_TRUE(cache.nearest("sys", {0.1}));  // 1 is now the most recent; 2 the least
  ASSERT_TRUE(cache.store("sys", {0.7}, converged(), state(4), INFINITY));
  EXPECT_EQ(cache.stats().entries, 3u);
  EXPECT_EQ(cache.stats().evictions, 1u);
  // 2 (at 0.3) is gone, and 0.1 and 0.5 are beyond reach (0.1) of 0.3.
  EXPECT_FALSE(cache.nearest("sys", {0.3}));
  EXPECT_EQ(cache.nearest("sys", {0.1})->state->unknowns[0], 1.0);
  EXPECT_EQ(cache.nearest("sys", {0.5})->state->unknowns[0], 3.0);
  EXPECT_EQ(cache.nearest("sys", {0.7})->state->unknowns[0], 4.0);
}

TEST(WarmCache, EvictsPastTheByteBound) {
  WarmCacheOptions o = oneShard(1000);
  o.max_bytes = 4000;  // a 6-unknown entry with its 6x6 Jacobian is ~ 600 bytes
  WarmCache cache(o);
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(cache.store("sys", {0.01 * i}, converged(), state(i), INFINITY));
  const auto s = cache.stats();
  EXPECT_LE(s.bytes, 4000u);
  EXPECT_GT(s.entries, 2u);
  EXPECT_LT(s.entries, 50u);
  EXPECT_EQ(s.evictions, 50u - s.entries);
  // The newest survived.
  EXPECT_EQ(cache.nearest("sys", {0.49})->state->unknowns[0], 49.0);
}

TEST(WarmCache, AnEntryLargerThanTheWholeBudgetIsNotStored) {
  WarmCacheOptions o = oneShard(10);
  o.max_bytes = 100;
  WarmCache cache(o);
  EXPECT_FALSE(cache.store("sys", {0.1}, converged(), state(1), INFINITY));
}

TEST_F(WarmCacheFiles, SaveAndLoadRoundTripKeepsStatesAndRecency) {
  const std::string file = path("cache.bin");
  {
    WarmCache cache(oneShard(100));
    for (int i = 0; i < 10; ++i)
      ASSERT_TRUE(cache.store(i % 2 ? "odd" : "even", {0.05 * i, 0.2}, converged(), state(i), INFINITY));
    ASSERT_TRUE(cache.nearest("even", {0.0, 0.2}));  // entry 0 becomes the most recent
    std::string error;
    ASSERT_TRUE(cache.save(file, &error)) << error;
  }
  EXPECT_FALSE(fs::exists(file + ".tmp." + std::to_string(::getpid())));  // renamed, not left behind
  {
    WarmCache cache(oneShard(100));
    const auto report = cache.load(file);
    ASSERT_TRUE(report.loaded) << report.problem;
    EXPECT_EQ(report.entries, 10u);
    auto seed = cache.nearest("odd", {0.05 * 7, 0.2});
    ASSERT_TRUE(seed);
    EXPECT_EQ(seed->distance, 0.0);
    EXPECT_EQ(seed->state->unknowns, state(7).unknowns);
    EXPECT_EQ(seed->state->jacobian, state(7).jacobian);
    EXPECT_EQ(seed->state->length_scale_mm, 500.0);
    EXPECT_EQ(seed->state->rigidity_scale_nmm2, 900.0);
  }
  {
    // A smaller cache keeps the most recently used: entry 0, then 9, 8.
    WarmCache cache(oneShard(3));
    ASSERT_TRUE(cache.load(file).loaded);
    EXPECT_EQ(cache.stats().entries, 3u);
    EXPECT_EQ(cache.nearest("even", {0.0, 0.2})->distance, 0.0);
    EXPECT_EQ(cache.nearest("odd", {0.05 * 9, 0.2})->distance, 0.0);
    EXPECT_EQ(cache.nearest("even", {0.05 * 8, 0.2})->distance, 0.0);
    EXPECT_GT(cache.nearest("odd", {0.05, 0.2}) ? cache.nearest("odd", {0.05, 0.2})->distance : 1.0, 0.0);
  }
}

TEST_F(WarmCacheFiles, StatesWithoutAJacobianRoundTrip) {
  const auto loaded = roundTrip(state(4, 12, false));
  ASSERT_TRUE(loaded);
  EXPECT_EQ(loaded->unknowns.size(), 12);
  EXPECT_EQ(loaded->jacobian.size(), 0);
}

TEST_F(WarmCacheFiles, ActuationAndTangentRoundTrip) {
  SolverState s = state(3, 6);
  s.actuation = {{100.0, 0.25, 0.02}, {40.0, -3.0, 0.01}};
  s.unknowns_per_actuation = Eigen::MatrixXd::Random(6, 6);
  const auto loaded = roundTrip(s);
  ASSERT_TRUE(loaded);
  ASSERT_EQ(loaded->actuation.size(), 2u);
  EXPECT_EQ(loaded->actuation[1].insertion_mm, 40.0);
  EXPECT_EQ(loaded->actuation[1].rotation_rad, -3.0);
  EXPECT_EQ(loaded->actuation[0].curvature_per_mm, 0.02);
  EXPECT_EQ(loaded->unknowns_per_actuation, s.unknowns_per_actuation);
}

TEST_F(WarmCacheFiles, CorruptTruncatedForeignAndMissingFilesAreReportedAndIgnored) {
  const std::string good = path("good.bin");
  {
    WarmCache cache(oneShard(10));
    for (int i = 0; i < 4; ++i) ASSERT_TRUE(cache.store("sys", {0.1 * i}, converged(), state(i), INFINITY));
    std::string error;
    ASSERT_TRUE(cache.save(good, &error)) << error;
  }
  std::string bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto write = [&](const std::string& name, const std::string& content) {
    std::ofstream out(path(name), std::ios::binary);
    out << content;
    return path(name);
  };
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  const std::vector<std::pair<std::string, std::string>> bad = {
      {write("flipped.bin", flipped), "checksum"},
      {write("truncated.bin", bytes.substr(0, bytes.size() - 13)), "checksum"},
      {write("foreign.bin", "{\"this is\": \"not a cache\"}\n"), "not a ccrd warm-start cache"},
      {write("empty.bin", ""), "not a ccrd warm-start cache"},
      {write("header-only.bin", bytes.substr(0, 20)), "not a ccrd warm-start cache"},
      {path("missing.bin"), "no such file"},
  };
  for (const auto& [file, why] : bad) {
    WarmCache cache(oneShard(10));
    ASSERT_TRUE(cache.store("keep", {0.5}, converged(), state(9), INFINITY));
    const auto report = cache.load(file);
    EXPECT_FALSE(report.loaded) << file;
    EXPECT_NE(report.problem.find(why), std::string::npos) << file << ": " << report.problem;
    EXPECT_EQ(cache.stats().entries, 1u) << file;  // nothing taken in, nothing lost
  }
  WarmCache cache(oneShard(10));
  EXPECT_TRUE(cache.load(good).loaded);
}

TEST_F(WarmCacheFiles, EarlierBinaryFilesAndFutureVersionsAreReportedAndIgnored) {
  // The hand-written binary format of earlier ccrd: "CCRWARM\0", u32 version
  // 2, u32 byte-order marker, u64 entry count 0, u64 checksum.
  std::string binary("CCRWARM\0", 8);
  const uint32_t version = 2, marker = 0x01020304u;
  const uint64_t count = 0, checksum = 0;
  binary.append(reinterpret_cast<const char*>(&version), sizeof version);
  binary.append(reinterpret_cast<const char*>(&marker), sizeof marker);
  binary.append(reinterpret_cast<const char*>(&count), sizeof count);
  binary.append(reinterpret_cast<const char*>(&checksum), sizeof checksum);
  // A file of a later ccrd: the same outer message with a higher version and
  // a content this ccrd does not know (its checksum intact).
  const std::string good = path("good.bin");
  {
    WarmCache cache(oneShard(10));
    ASSERT_TRUE(cache.store("sys", {0.1}, converged(), state(1), INFINITY));
    std::string error;
    ASSERT_TRUE(cache.save(good, &error)) << error;
  }
  ccr::ccrd::WarmCacheFile future;
  {
    std::ifstream in(good, std::ios::binary);
    ASSERT_TRUE(future.ParseFromIstream(&in));
  }
  EXPECT_EQ(future.format(), "ccrd warm-start cache");
  EXPECT_EQ(future.version(), 3u);
  future.set_version(4);
  future.set_content("a layout this ccrd has never seen");
  uint64_t sum = 1469598103934665603ull;
  for (const char c : future.content()) sum = (sum ^ static_cast<unsigned char>(c)) * 1099511628211ull;
  future.set_content_fnv1a(sum);

  const std::vector<std::pair<std::string, std::string>> old = {
      {binary, "the binary format of an earlier ccrd (format version 2)"},
      {future.SerializeAsString(), "format version 4, this ccrd reads version 3"},
  };
  for (const auto& [content, why] : old) {
    {
      std::ofstream out(path("old.bin"), std::ios::binary);
      out << content;
    }
    WarmCache cache(oneShard(10));
    ASSERT_TRUE(cache.store("keep", {0.5}, converged(), state(9), INFINITY));
    const auto report = cache.load(path("old.bin"));
    EXPECT_FALSE(report.loaded) << why;
    EXPECT_FALSE(report.missing) << why;
    EXPECT_NE(report.problem.find(why), std::string::npos) << report.problem;
    EXPECT_EQ(cache.stats().entries, 1u) << why;  // nothing taken in, nothing lost
  }
}

TEST_F(WarmCacheFiles, SavingIntoAMissingDirectoryFailsWithAReason) {
  WarmCache cache(oneShard(10));
  std::string error;
  EXPECT_FALSE(cache.save(path("no/such/dir/cache.bin"), &error));
  EXPECT_NE(error.find("cannot create"), std::string::npos) << error;
}

TEST(WarmCache, ConcurrentLookupsAndStoresStayConsistent) {
  WarmCacheOptions o;
  o.max_entries = 256;
  o.shards = 8;
  o.max_distance = 0.05;
  o.min_store_distance = 1e-3;
  WarmCache cache(o);
  const bool sanitizer = std::getenv("CCR_SANITIZER_BUILD") != nullptr;
  const int threads = 8, per_thread = sanitizer ? 2000 : 20000;
  std::atomic<long> lookups{0};
  std::vector<std::thread> workers;
  for (int t = 0; t < threads; ++t) {
    workers.emplace_back([&, t] {
      std::mt19937 rng(t);
      std::uniform_real_distribution<double> u(0.0, 1.0);
      for (int i = 0; i < per_thread; ++i) {
        const std::vector<double> key = {u(rng), u(rng), u(rng)};
        auto seed = cache.nearest(t % 2 ? "a" : "b", key);
        lookups.fetch_add(1);
        if (seed) {
          ASSERT_EQ(seed->state->unknowns.size(), 6);
          ASSERT_LE(seed->distance, 0.05);
        }
        cache.store(t % 2 ? "a" : "b", key, converged(), state(i), seed ? seed->distance : INFINITY);
      }
    });
  }
  for (auto& w : workers) w.join();
  const auto s = cache.stats();
  EXPECT_EQ(static_cast<long>(s.hits + s.misses), lookups.load());
  EXPECT_LE(s.entries, 256u);
  EXPECT_EQ(s.stores - s.evictions, s.entries);
  EXPECT_GT(s.hits, 0u);
}

}  // namespace
