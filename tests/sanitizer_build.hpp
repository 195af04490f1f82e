// Whether the tests run under deploy/test.sh's sanitizer build, which sets
// CCR_SANITIZER_BUILD=1: the solver runs 10-30 times slower there and the
// test code itself is unoptimised, so long tests take fewer draws and timing
// bounds widen. One definition for every test binary.
#pragma once

#include <cstdlib>
#include <string>

namespace ccr::test {

inline bool sanitizerBuild() {
  const char* v = std::getenv("CCR_SANITIZER_BUILD");
  return v != nullptr && std::string(v) == "1";
}

}  // namespace ccr::test
