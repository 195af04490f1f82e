find_package(GTest REQUIRED)
include(GoogleTest)

# The sanitizer build (deploy/test.sh's second, at -O1) compiles the test code
# itself without optimisation: that halves the compile of its units (a unit-test
# batch 126 -> 59 s), the longest part of the 2-core CI run, while what the tests
# exercise, the libraries and the independent reference, keeps -O1.
function(ccr_unoptimised_under_sanitizers target)
  if(CCR_SANITIZE OR CCR_TSAN)
    target_compile_options(${target} PRIVATE -O0)
  endif()
endfunction()

# Unit tests of the model and I/O: every tests/unit/*.cpp (each file one topic).
file(GLOB CCR_UNIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
# The independent world-frame formulation used as a reference by the tests: a
# library of its own, so that it keeps the build's optimisation when the test
# code itself does not (below).
file(GLOB CCR_REFERENCE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/reference/*.cpp)
add_library(ccr_test_reference STATIC ${CCR_REFERENCE_SOURCES})
target_include_directories(ccr_test_reference PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ccr_test_reference PUBLIC ccr_model)
add_executable(ccr_unit_tests ${CCR_UNIT_TEST_SOURCES})
ccr_unoptimised_under_sanitizers(ccr_unit_tests)
# Compiled in batches (CMake unity build): each file alone parses and
# instantiates the same Eigen and GoogleTest code again.
set_target_properties(ccr_unit_tests PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 4)
target_include_directories(ccr_unit_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
# ccr_warm_cache: ccrd's warm-start cache has no gRPC and is unit-tested here.
target_link_libraries(ccr_unit_tests PRIVATE ccr_test_reference ccr_report ccr_io ccr_model ccr_warm_cache GTest::gtest_main
                                             Threads::Threads)
target_compile_definitions(ccr_unit_tests PRIVATE CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
gtest_discover_tests(ccr_unit_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 600)

# Integration tests: run the real binaries as processes.
file(GLOB CCR_INTEGRATION_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*.cpp)
# (integration/server_*.cpp, the ccrd tests, are their own executable below.)
list(FILTER CCR_INTEGRATION_TEST_SOURCES EXCLUDE REGEX "/server_[^/]*\\.cpp$")
if(CCR_INTEGRATION_TEST_SOURCES)
  add_executable(ccr_integration_tests ${CCR_INTEGRATION_TEST_SOURCES})
  ccr_unoptimised_under_sanitizers(ccr_integration_tests)
  set_target_properties(ccr_integration_tests PROPERTIES UNITY_BUILD ON)  # one batch: the files share their heavy headers
  target_include_directories(ccr_integration_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(ccr_integration_tests PRIVATE ccr_io ccr_model GTest::gtest_main Threads::Threads)
  target_compile_definitions(ccr_integration_tests PRIVATE
    CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CCR_CLI="$<TARGET_FILE:ccr>")
  add_dependencies(ccr_integration_tests ccr)
  gtest_discover_tests(ccr_integration_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 600)
endif()

# ccrd as a process: every test starts a real ccrd on a free loopback port
# (127.0.0.1 only) and talks to it with ccr::Client, the ccr CLI, ccr-load
# and the Python example.
file(GLOB CCR_SERVER_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/server_*.cpp)
if(CCR_SERVER_TEST_SOURCES)
  add_executable(ccr_server_tests ${CCR_SERVER_TEST_SOURCES})
  ccr_unoptimised_under_sanitizers(ccr_server_tests)
  # In batches, as the unit tests: each file alone parses the same gRPC,
  # protobuf and GoogleTest headers again (25-55 s per file on the CI host).
  set_target_properties(ccr_server_tests PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 3)
  target_include_directories(ccr_server_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(ccr_server_tests PRIVATE ccr_client ccr_io ccr_model GTest::gtest_main Threads::Threads)
  target_compile_definitions(ccr_server_tests PRIVATE
    CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CCRD_BIN="$<TARGET_FILE:ccrd>"
    CCR_CLI="$<TARGET_FILE:ccr>"
    CCR_LOAD_BIN="$<TARGET_FILE:ccr-load>"
    CCR_PYTHON_EXAMPLE="${PROJECT_SOURCE_DIR}/client/python/ccr_client_example.py"
    CCR_PYTHON_STUBS="${PROJECT_BINARY_DIR}/python")
  add_dependencies(ccr_server_tests ccrd ccr ccr-load)
  if(TARGET ccr_python_stubs)
    add_dependencies(ccr_server_tests ccr_python_stubs)
  endif()
  # Label tsan: the server, DDS and web tests are the ThreadSanitizer run's
  # (deploy/test.sh builds only their executables there).
  gtest_discover_tests(ccr_server_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 300 LABELS tsan)
endif()

if(CCR_BUILD_BENCHMARKS)
  # Benchmarks (Google Benchmark); built with the tests, run by hand or `ccr bench`.
  find_package(benchmark QUIET)
  file(GLOB CCR_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
  if(benchmark_FOUND AND CCR_BENCH_SOURCES)
    add_executable(ccr_benchmarks ${CCR_BENCH_SOURCES})
    target_link_libraries(ccr_benchmarks PRIVATE ccr_report ccr_io ccr_model benchmark::benchmark)
    # The rod kernels are private to the model library (src/rod/): benchmarked here directly.
    target_include_directories(ccr_benchmarks PRIVATE ${PROJECT_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR})
    target_compile_definitions(ccr_benchmarks PRIVATE CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  endif()

  # The equilibrium study behind docs/model.md's assembly path: run by
  # hand for the long runs; short runs below are tests.
  add_executable(ccr_path_study ${CMAKE_CURRENT_SOURCE_DIR}/study/path_study.cpp)
  target_link_libraries(ccr_path_study PRIVATE ccr_test_reference ccr_io ccr_model)
  target_include_directories(ccr_path_study PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(ccr_path_study PRIVATE CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  # Its short run: fails if ccr fails where the independent
  # reference converges, or ends elsewhere unflagged. About 3 s.
  add_test(NAME PathStudy.RevoluteShortRun COMMAND ccr_path_study --kind revolute --draws 30 --seed 7)
  add_test(NAME PathStudy.ThreeRobotsShortRun COMMAND ccr_path_study --kind three-robots --draws 8 --seed 7)
  add_test(NAME PathStudy.ComanipulationShortRun COMMAND ccr_path_study --kind comanipulation --draws 8 --seed 7)
  # Workspace sampling's cost and answers: run by hand.
  add_executable(ccr_workspace_study ${CMAKE_CURRENT_SOURCE_DIR}/study/workspace_study.cpp)
  target_link_libraries(ccr_workspace_study PRIVATE ccr_io ccr_model)
  target_compile_definitions(ccr_workspace_study PRIVATE CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  # IK time and reproducibility over the study's draws: by hand.
  add_executable(ccr_ik_study ${CMAKE_CURRENT_SOURCE_DIR}/study/ik_study.cpp)
  target_link_libraries(ccr_ik_study PRIVATE ccr_io ccr_model)
  target_include_directories(ccr_ik_study PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
endif()

# The user documentation (tests/docs/): every field of ccr.proto has its row in
# docs/case-format.md; the commands marked runnable in README.md and docs/ run
# as written on this build (each page in a network namespace of its own; the
# sanitizer tree would only make them slower, not check more).
add_test(NAME Docs.EveryProtoFieldIsDocumented
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/check_case_format.py
                 ${PROJECT_SOURCE_DIR}/proto/ccr/v1/ccr.proto ${PROJECT_SOURCE_DIR}/docs/case-format.md)
add_test(NAME Docs.RunnableCommandsRunAsWritten
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/run_doc_commands.py --source ${PROJECT_SOURCE_DIR}
                 --build ${PROJECT_BINARY_DIR} --work ${CMAKE_CURRENT_BINARY_DIR}/doc-commands)
set_tests_properties(Docs.RunnableCommandsRunAsWritten PROPERTIES LABELS no_sanitizer TIMEOUT 900 SKIP_RETURN_CODE 77)
# No issue numbers or dates in the guide and the sources: a clone has no
# issue tracker, and what changed when belongs in CHANGELOG.md.
add_test(NAME Docs.NoIssueNumbersOrDates
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/check_no_history.py ${PROJECT_SOURCE_DIR})

# Deployment: the installed tree used by a separate project (find_package(ccr)
# and pkg-config), and the systemd unit. The install test builds another project
# against libraries that, in the sanitizer build, need the sanitizer runtime at
# link time; it checks packaging, which that build does not change.
add_test(NAME deploy.install_consumer
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy/install_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/install-test)
set_tests_properties(deploy.install_consumer PROPERTIES LABELS no_sanitizer TIMEOUT 300)
add_test(NAME deploy.systemd_unit
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy/systemd_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/systemd-test)
set_tests_properties(deploy.systemd_unit PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
# Replicas across hosts in network namespaces the test makes (root; exit 77,
# a skip, without it, but a failure under CI=true). About 15 s; what it checks
# is the network path, which the sanitizer build does not change.
add_test(NAME deploy.netns_replicas
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy/netns_replicas_test.sh ${PROJECT_BINARY_DIR}
                 ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/netns-replicas-test)
set_tests_properties(deploy.netns_replicas PROPERTIES LABELS no_sanitizer TIMEOUT 180 SKIP_RETURN_CODE 77)
# The container and Kubernetes files against the built ccrd (no engine or cluster here).
add_test(NAME deploy.k8s_manifests
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/deploy/manifests_test.py --ccrd $<TARGET_FILE:ccrd>
                 --ccr $<TARGET_FILE:ccr> --source ${PROJECT_SOURCE_DIR} --work ${CMAKE_CURRENT_BINARY_DIR}/manifests-test)
set_tests_properties(deploy.k8s_manifests PROPERTIES TIMEOUT 180)
# The container image (deploy/Containerfile's prebuilt stage: this build's
# install tree on the Debian 12 base of deploy/container-base.sh), built with
# podman and run with the Deployment's arguments and pod security: health,
# a Solve equal to `ccr solve`, the SIGTERM drain. Root and podman (exit 77, a
# skip, where podman cannot run; a failure under CI=true). The first run makes
# the base (debootstrap, cached), later ones reuse it and podman's layers; not
# in the sanitizer runs (an image holds the Release programs).
add_test(NAME deploy.container
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/deploy/container_test.py --build ${PROJECT_BINARY_DIR}
                 --source ${PROJECT_SOURCE_DIR} --ccr $<TARGET_FILE:ccr> --work ${CMAKE_CURRENT_BINARY_DIR}/container-test)
set_tests_properties(deploy.container PROPERTIES LABELS "no_sanitizer;container" TIMEOUT 900 SKIP_RETURN_CODE 77)
# The Python package (client/python) installed offline into a fresh venv
# (Debian's pip, --system-site-packages) and its tests against three ccrd
# replicas; first its generated stubs must be the build's.
if(TARGET ccr_python_stubs)
  add_test(NAME python.package
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/package_test.py --ccrd $<TARGET_FILE:ccrd>
                   --ccr $<TARGET_FILE:ccr> --source ${PROJECT_SOURCE_DIR} --stubs ${PROJECT_BINARY_DIR}/python
                   --work ${CMAKE_CURRENT_BINARY_DIR}/python-package-test)
  set_tests_properties(python.package PROPERTIES TIMEOUT 300)
endif()
# A full disk under the cache file (root: a tmpfs in a mount namespace of its own).
add_test(NAME deploy.full_disk
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy/full_disk_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/full-disk-test)
set_tests_properties(deploy.full_disk PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77)

# The DDS bridge (tests/dds/): a real ccrd --dds, the sim tools and Cyclone
# participants, all on the loopback interface (CYCLONEDDS_URI below); each
# test has its own DDS domain id, so parallel tests never hear each other.
file(GLOB CCR_DDS_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/dds/*.cpp)
if(CCR_DDS_TEST_SOURCES)
  add_executable(ccr_dds_tests ${CCR_DDS_TEST_SOURCES})
  ccr_unoptimised_under_sanitizers(ccr_dds_tests)
  set_target_properties(ccr_dds_tests PROPERTIES UNITY_BUILD ON)  # one batch: the files share their heavy headers
  target_include_directories(ccr_dds_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(ccr_dds_tests PRIVATE ccr_dds ccr_client ccr_io ccr_model GTest::gtest_main Threads::Threads)
  target_compile_definitions(ccr_dds_tests PRIVATE
    CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CCR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CCRD_BIN="$<TARGET_FILE:ccrd>"
    CCR_CLI="$<TARGET_FILE:ccr>"
    CCR_SIM_DRIVER="$<TARGET_FILE:ccr-sim-driver>"
    CCR_SIM_TRACKER="$<TARGET_FILE:ccr-sim-tracker>"
    CCR_LOAD_BIN="$<TARGET_FILE:ccr-load>"
    CCR_IGTL_RECEIVER="$<TARGET_FILE:ccr-test-igtl-receiver>")
  # The OpenIGTLink receiver of the --igtl-out tests (3D Slicer's stand-in).
  find_package(OpenIGTLink REQUIRED)
  add_executable(ccr-test-igtl-receiver ${CMAKE_CURRENT_SOURCE_DIR}/dds/igtl/igtl_receiver.cpp)
  target_include_directories(ccr-test-igtl-receiver SYSTEM PRIVATE ${OpenIGTLink_INCLUDE_DIRS})
  target_link_directories(ccr-test-igtl-receiver PRIVATE ${OpenIGTLink_LIBRARY_DIRS})
  target_link_libraries(ccr-test-igtl-receiver PRIVATE ${OpenIGTLink_LIBRARIES})
  add_dependencies(ccr_dds_tests ccrd ccr ccr-sim-driver ccr-sim-tracker ccr-load ccr-test-igtl-receiver)
  gtest_discover_tests(ccr_dds_tests DISCOVERY_TIMEOUT 120
    PROPERTIES TIMEOUT 300 LABELS "dds;tsan"
               ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
  # The namespace lab (root; exit 77 = skipped, except under CI=true where it
  # fails loudly): its own Cyclone configuration, on its own lab0 interfaces.
  add_test(NAME DdsLab.NamespaceLabLinkDownStaleUpResume
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/dds/lab_netns_test.sh ${PROJECT_BINARY_DIR})
  set_tests_properties(DdsLab.NamespaceLabLinkDownStaleUpResume PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 240
                       LABELS "dds;root")
  # DDS Security with throwaway certificates (openssl): who may publish.
  add_test(NAME DdsSecurity.UnauthenticatedPublisherNotHeardAuthenticatedOneIs
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/dds/security_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
  set_tests_properties(DdsSecurity.UnauthenticatedPublisherNotHeardAuthenticatedOneIs PROPERTIES TIMEOUT 240
                       LABELS dds)
endif()

# The web view (tests/web/): a real ccrd --http on 127.0.0.1 (and
# --dds on the loopback-pinned Cyclone, the real ccr-sim-driver streaming);
# the test is the page (Beast HTTP/WebSocket clients, a socket that stops
# reading), ccr::Client for gRPC and a DDS peer. Each test its own DDS domain
# (171..179). The WebSocket server runs under the sanitizers too.
file(GLOB CCR_WEB_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/*.cpp)
if(CCR_WEB_TEST_SOURCES)
  find_package(Boost 1.74 REQUIRED)  # Beast: the test's HTTP and WebSocket clients
  add_executable(ccr_web_tests ${CCR_WEB_TEST_SOURCES})
  ccr_unoptimised_under_sanitizers(ccr_web_tests)
  target_include_directories(ccr_web_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(ccr_web_tests PRIVATE ccr_dds ccr_client ccr_io ccr_model Boost::headers GTest::gtest_main
                                              Threads::Threads)
  target_compile_definitions(ccr_web_tests PRIVATE
    CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CCR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CCRD_BIN="$<TARGET_FILE:ccrd>"
    CCR_CLI="$<TARGET_FILE:ccr>"
    CCR_SIM_DRIVER="$<TARGET_FILE:ccr-sim-driver>"
    CCR_SIM_TRACKER="$<TARGET_FILE:ccr-sim-tracker>")
  add_dependencies(ccr_web_tests ccrd ccr ccr-sim-driver ccr-sim-tracker)
  gtest_discover_tests(ccr_web_tests DISCOVERY_TIMEOUT 120
    PROPERTIES TIMEOUT 120 LABELS "web;tsan"
               ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
  # The page in Debian's headless Chromium, driven by playwright-core
  # (tests/web/package-lock.json, no browser download): live tip, slider =
  # `ccr solve`, workspace, the README's screenshots (into the build tree).
  # Exit 77 (skipped) without chromium or the npm packages, a failure under CI=true.
  add_test(NAME WebBrowser.LiveViewSlidersAndWorkspaceInChromium
           COMMAND /usr/bin/node ${CMAKE_CURRENT_SOURCE_DIR}/web/browser_test.js
                   --ccrd $<TARGET_FILE:ccrd> --ccr $<TARGET_FILE:ccr> --driver $<TARGET_FILE:ccr-sim-driver>
                   --tracker $<TARGET_FILE:ccr-sim-tracker>
                   --source ${PROJECT_SOURCE_DIR} --work ${CMAKE_CURRENT_BINARY_DIR}/web-browser-test
                   --screens ${CMAKE_CURRENT_BINARY_DIR}/web-screens --dds-domain 179)
  set_tests_properties(WebBrowser.LiveViewSlidersAndWorkspaceInChromium PROPERTIES
                       LABELS "web;dds;no_sanitizer" TIMEOUT 150 SKIP_RETURN_CODE 77
                       ENVIRONMENT "CYCLONEDDS_URI=file://${PROJECT_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
endif()

# Calibration: the recording format and the fit (tests/calibration/), an
# executable of its own as the fits take seconds each.
add_executable(ccr_calibration_tests ${CMAKE_CURRENT_SOURCE_DIR}/calibration/calibration_test.cpp)
ccr_unoptimised_under_sanitizers(ccr_calibration_tests)
target_include_directories(ccr_calibration_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(ccr_calibration_tests PRIVATE ccr_io ccr_model GTest::gtest_main Threads::Threads)
target_compile_definitions(ccr_calibration_tests PRIVATE CCR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
                                                    CCR_CLI="$<TARGET_FILE:ccr>")
add_dependencies(ccr_calibration_tests ccr)
gtest_discover_tests(ccr_calibration_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 600)
