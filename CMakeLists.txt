cmake_minimum_required(VERSION 3.25)
project(ccr VERSION 0.1.0 LANGUAGES C CXX)

# ccr: cooperative continuum robot model service. Every dependency comes from
# Debian 12 packages (deploy/install-deps.sh installs them).

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CCR_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CCR_BUILD_TESTS "Build the test suite and benchmarks" ON)
# Benchmarks and the equilibrium study are run by hand, not by ctest: the
# sanitizer build of deploy/test.sh leaves them out (18 s of its build).
option(CCR_BUILD_BENCHMARKS "With the tests, also build the benchmarks and the path study" ON)
# The lane sweeps of the Jacobian (src/rod/rod_lanes.hpp) are written for
# the vector units, in blocks of the vector width the compiler targets
# (rod.hpp's kVectorDoubles): on AVX-512 cores eight lanes cost 1.3-2.5 single
# sweeps with -march=native and several times more without; on an AVX2 host
# about 4. ccr is built where it runs (deploy/run.sh); turn this off to build
# a binary for other machines.
option(CCR_NATIVE_ARCH "Compile for the build machine's instruction set (-march=native)" ON)

add_compile_options(-Wall -Wextra)
if(CCR_NATIVE_ARCH)
  add_compile_options(-march=native)
  # Eigen's own AVX-512 kernels make GCC 12 warn inside avx512fintrin.h
  # (false positives: masked partial loads of 6-vectors, GCC bug 105593) and
  # gain nothing measurable on ccr's 3x3 and 6x6 algebra (the cold solve's
  # time is the same); the compiler still vectorises the lane loops. One definition for
  # every target, so that Eigen types have one layout everywhere.
  add_compile_definitions(EIGEN_DONT_VECTORIZE)
elseif(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # Without -march the lane kernels' 4-wide vectors (src/rod/rod_pair.hpp) are
  # returned in memory, not in AVX registers, and GCC notes that this differs
  # from an AVX build's calling convention (-Wpsabi). Every object of a build
  # is compiled alike and those functions are inline templates, never an
  # interface between two builds.
  add_compile_options(-Wno-psabi)
endif()
if(CCR_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
# ThreadSanitizer (deploy/test.sh's TSan stage): data races between gRPC's
# threads, the solver pool, Cyclone's receive threads, the DDS bridge's worker
# and the web thread. It cannot be combined with AddressSanitizer in one
# process; the system libraries (gRPC, protobuf, Cyclone) are not instrumented,
# see tests/tsan.supp for what that means and what is suppressed.
option(CCR_TSAN "Build with ThreadSanitizer (exclusive with CCR_SANITIZE and CCR_FUZZ)" OFF)
if(CCR_TSAN)
  if(CCR_SANITIZE OR CCR_FUZZ)
    message(FATAL_ERROR "CCR_TSAN cannot be combined with CCR_SANITIZE or CCR_FUZZ (one sanitizer runtime per process)")
  endif()
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
  # GCC warns that TSan does not model std::atomic_thread_fence, which
  # Boost.Asio's handler invocation uses (std_fenced_block). Asio hands work
  # between threads under its scheduler's mutex, which TSan does see, so the
  # fences hide no ordering TSan needs; the diagnostic changes no code.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    add_compile_options(-Wno-tsan)
  endif()
endif()
# Fuzzing (tests/fuzz/, clang's libFuzzer): coverage instrumentation and the
# sanitizers for every object; only the fuzz targets link the fuzzer's main.
option(CCR_FUZZ "Build the libFuzzer targets of tests/fuzz (needs clang)" OFF)
if(CCR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "CCR_FUZZ needs clang (-DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)

# --- protobuf schema: the case format is the solve request (docs/case-format.md) ---
set(CCR_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR}/proto)
set(CCR_PROTO_FILES ${CCR_PROTO_DIR}/ccr/v1/ccr.proto)
set(CCR_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${CCR_GEN_DIR}/ccr/v1)
add_custom_command(
  OUTPUT ${CCR_GEN_DIR}/ccr/v1/ccr.pb.cc ${CCR_GEN_DIR}/ccr/v1/ccr.pb.h
  COMMAND protobuf::protoc --cpp_out=${CCR_GEN_DIR} -I ${CCR_PROTO_DIR} ${CCR_PROTO_FILES}
  DEPENDS ${CCR_PROTO_FILES}
  COMMENT "protoc ccr/v1/ccr.proto")
add_library(ccr_proto STATIC ${CCR_GEN_DIR}/ccr/v1/ccr.pb.cc)
target_include_directories(ccr_proto PUBLIC ${CCR_GEN_DIR})
target_link_libraries(ccr_proto PUBLIC protobuf::libprotobuf)
# Generated code is not ours to warn about.
target_compile_options(ccr_proto PRIVATE -w)

# --- libccr: the model. src/ holds its compiled sources and private headers,
# --- one folder a layer (src/README.md): numerics and model description at the
# --- bottom, then the rod kernels, the solver, IK and the reachable set ---
add_library(ccr_model STATIC
  src/model/options.cpp src/model/system.cpp src/model/validate.cpp src/model/actuation.cpp
  src/numerics/eigenvalues.cpp
  src/solver/solver.cpp src/solver/solver_evaluate.cpp src/solver/solver_loads.cpp src/solver/solver_corrector.cpp
  src/solver/solver_path.cpp src/solver/solver_branch.cpp src/solver/solver_fallbacks.cpp
  src/solver/solver_sensitivity.cpp src/solver/jacobian.cpp
  src/solver/warm_then_cold.cpp
  src/ik/ik.cpp src/ik/ik_object.cpp
  src/reachable_set/reachable_set.cpp src/reachable_set/convex_hull.cpp
  src/calibration/calibration.cpp src/calibration/calibration_report.cpp)
target_include_directories(ccr_model PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                     PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(ccr_model PUBLIC Eigen3::Eigen)

# --- case I/O: JSON (protobuf JSON mapping) <-> CaseSpec / Solution ---
add_library(ccr_io STATIC src/io/case_io.cpp src/io/json_scan.cpp src/io/recording.cpp)
target_include_directories(ccr_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(ccr_io PUBLIC ccr_model ccr_proto)

# --- the paper report and SVG plots: output of the command line, not model ---
add_library(ccr_report STATIC src/report/report.cpp src/report/svg.cpp)
target_include_directories(ccr_report PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ccr_report PUBLIC ccr_model)

# --- the ccr command line ---
add_executable(ccr client/ccr_main.cpp)
target_link_libraries(ccr PRIVATE ccr_report ccr_io ccr_model)

# --- the DDS types (idl/): Cyclone DDS, found here so that server/, client/
# --- and tests/ all see its imported targets ---
find_package(CycloneDDS REQUIRED)
add_subdirectory(idl)

# --- ccrd (server/) and its client library, remote CLI and load generator (client/) ---
add_subdirectory(server)
add_subdirectory(client)

if(CCR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

if(CCR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Installation: cmake --install (programs, libccr, headers, CMake package, pkg-config).
include(deploy/cmake/install.cmake)
