# libFuzzer targets (clang only: configure with CMAKE_CXX_COMPILER=clang++ and
# CCR_FUZZ=ON; deploy/test.sh does, and tests/fuzz/run_fuzz.sh runs them).
# They need the case format and the system build, not the solver, so they
# compile just those sources (with the fuzzer's coverage and ASan+UBSan, set
# for the whole build by the top-level CMakeLists.txt).
add_library(ccr_fuzz_model STATIC
  ${PROJECT_SOURCE_DIR}/src/io/case_io.cpp ${PROJECT_SOURCE_DIR}/src/io/json_scan.cpp
  ${PROJECT_SOURCE_DIR}/src/model/validate.cpp ${PROJECT_SOURCE_DIR}/src/model/system.cpp
  ${PROJECT_SOURCE_DIR}/src/model/options.cpp ${PROJECT_SOURCE_DIR}/src/model/actuation.cpp)
target_include_directories(ccr_fuzz_model PUBLIC ${PROJECT_SOURCE_DIR}/include PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(ccr_fuzz_model PUBLIC ccr_proto Eigen3::Eigen)

foreach(fuzzer case_json_fuzz case_proto_fuzz)
  add_executable(${fuzzer} ${fuzzer}.cpp)
  target_link_libraries(${fuzzer} PRIVATE ccr_fuzz_model)
  target_link_options(${fuzzer} PRIVATE -fsanitize=fuzzer)
endforeach()
add_executable(ccr_fuzz_proto_seeds proto_seeds.cpp)
target_link_libraries(ccr_fuzz_proto_seeds PRIVATE ccr_fuzz_model)
add_custom_target(ccr_fuzzers DEPENDS case_json_fuzz case_proto_fuzz ccr_fuzz_proto_seeds)
