// gtest names for tests parameterised by the cases under tests/data: a case
// file name such as "public-weld-3d" becomes "public_weld_3d" (gtest allows
// only letters, digits and underscores).
#pragma once

#include <gtest/gtest.h>

#include <string>

namespace ccr::test {

inline std::string testNameOfCase(std::string case_name) {
  for (char& c : case_name)
    if (c == '-') c = '_';
  return case_name;
}

/// For INSTANTIATE_TEST_SUITE_P with const char* case names.
inline std::string caseTestName(const ::testing::TestParamInfo<const char*>& info) {
  return testNameOfCase(info.param);
}

}  // namespace ccr::test
