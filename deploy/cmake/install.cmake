# `cmake --install BUILD [--prefix DIR]`: the programs, the model library
# (libccr: ccr_model, ccr_io and the protobuf code of the case format), its
# headers, an exported CMake package (find_package(ccr) -> ccr::model,
# ccr::io) and a pkg-config file (ccr.pc). Included last by the top-level
# CMakeLists.txt, so that every target exists; the target definitions there
# stay as they are and only their usage requirements are made relocatable here.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(CCR_INSTALL_CMAKEDIR ${CMAKE_INSTALL_LIBDIR}/cmake/ccr)

# Build-tree include directories become install-tree ones in the export.
set_property(TARGET ccr_model PROPERTY INTERFACE_INCLUDE_DIRECTORIES
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_property(TARGET ccr_io PROPERTY INTERFACE_INCLUDE_DIRECTORIES
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_property(TARGET ccr_proto PROPERTY INTERFACE_INCLUDE_DIRECTORIES
  $<BUILD_INTERFACE:${CCR_GEN_DIR}> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)

# No compile flag travels with the targets. The library is compiled with
# -march=native and EIGEN_DONT_VECTORIZE (see the top-level CMakeLists.txt),
# a consumer with whatever it likes: the installed headers mean the same
# either way. Their structs hold fixed-size Eigen types only as DontAlign
# (include/ccr/math.hpp), whose layout no alignment setting changes, and
# dynamic ones, a pointer and sizes; the SIMD rod kernels, whose lane width
# follows -march, are private (src/rod/). Heap blocks pass between the two
# sides, so both must allocate them with plain malloc: math.hpp stops a
# consumer whose Eigen would align them by hand (AVX enabled) at compile time.
set(CCR_PC_CFLAGS "")

set_target_properties(ccr_model PROPERTIES EXPORT_NAME model)
set_target_properties(ccr_io PROPERTIES EXPORT_NAME io)
set_target_properties(ccr_proto PROPERTIES EXPORT_NAME proto)

install(TARGETS ccr_model ccr_io ccr_proto
  EXPORT ccrTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
# The headers of the installed libraries (ccr::model, ccr::io), and only
# those: report.hpp and svg.hpp belong to ccr_report, the command line's
# output, which is not installed.
install(FILES
  ${PROJECT_SOURCE_DIR}/include/ccr/actuation.hpp ${PROJECT_SOURCE_DIR}/include/ccr/case.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/case_io.hpp ${PROJECT_SOURCE_DIR}/include/ccr/catheters.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/ik.hpp ${PROJECT_SOURCE_DIR}/include/ccr/ik_object.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/jacobian.hpp ${PROJECT_SOURCE_DIR}/include/ccr/math.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/options.hpp ${PROJECT_SOURCE_DIR}/include/ccr/solver.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/system.hpp ${PROJECT_SOURCE_DIR}/include/ccr/validate.hpp ${PROJECT_SOURCE_DIR}/include/ccr/warm_then_cold.hpp
  ${PROJECT_SOURCE_DIR}/include/ccr/reachable_set.hpp
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/ccr)
# The case format's protobuf messages (ccr::v1::Case ...), for consumers that
# build requests themselves.
install(FILES ${CCR_GEN_DIR}/ccr/v1/ccr.pb.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/ccr/v1)
install(FILES ${PROJECT_SOURCE_DIR}/proto/ccr/v1/ccr.proto DESTINATION ${CMAKE_INSTALL_DATADIR}/ccr/proto/ccr/v1)

install(EXPORT ccrTargets NAMESPACE ccr:: DESTINATION ${CCR_INSTALL_CMAKEDIR})
configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/ccrConfig.cmake.in
  ${PROJECT_BINARY_DIR}/ccrConfig.cmake INSTALL_DESTINATION ${CCR_INSTALL_CMAKEDIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/ccrConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/ccrConfig.cmake ${PROJECT_BINARY_DIR}/ccrConfigVersion.cmake
  DESTINATION ${CCR_INSTALL_CMAKEDIR})

# prefix relative to the .pc file itself, so `cmake --install --prefix DIR`
# (which changes the prefix after configuring) still gives a right file.
file(RELATIVE_PATH CCR_PC_TO_PREFIX /prefix/${CMAKE_INSTALL_LIBDIR}/pkgconfig /prefix)
configure_file(${CMAKE_CURRENT_LIST_DIR}/ccr.pc.in ${PROJECT_BINARY_DIR}/ccr.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/ccr.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The programs. Targets that another part of the tree adds later (the DDS
# simulators) are installed when they exist.
set(CCR_INSTALLED_PROGRAMS ccrd ccr ccr-load)
foreach(program ccr-sim-driver ccr-sim-tracker)
  if(TARGET ${program})
    list(APPEND CCR_INSTALLED_PROGRAMS ${program})
  endif()
endforeach()
install(TARGETS ${CCR_INSTALLED_PROGRAMS} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

include(${CMAKE_CURRENT_LIST_DIR}/service.cmake)  # the systemd unit and the lab's files under /etc/ccr
