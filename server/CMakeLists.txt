# ccrd: the gRPC model service. Every dependency is a Debian 12 package:
# libgrpc++-dev 1.51 + protobuf-compiler-grpc (stubs generated here at build
# time), grpc-proto (grpc.health.v1 for clients), libboost-dev (Asio thread
# pool), prometheus-cpp-dev (metrics), libssl-dev (SHA-256 of systems).
find_package(gRPC CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
# libopenigtlink-dev 1.11: variables, no imported targets.
find_package(OpenIGTLink REQUIRED)

# --- generated gRPC code: ccr.v1.ModelService, grpc.health.v1 (client side),
# --- the ccrd configuration message ---
set(CCR_GRPC_HEALTH_PROTO_DIR /usr/share/grpc-proto)
if(NOT EXISTS ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto)
  message(FATAL_ERROR "grpc/health/v1/health.proto not found under ${CCR_GRPC_HEALTH_PROTO_DIR} (apt install grpc-proto)")
endif()
file(MAKE_DIRECTORY ${CCR_GEN_DIR}/grpc/health/v1 ${CCR_GEN_DIR}/ccrd)
add_custom_command(
  OUTPUT ${CCR_GEN_DIR}/ccr/v1/ccr.grpc.pb.cc ${CCR_GEN_DIR}/ccr/v1/ccr.grpc.pb.h
  COMMAND protobuf::protoc --grpc_out=${CCR_GEN_DIR} --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
          -I ${CCR_PROTO_DIR} ${CCR_PROTO_FILES}
  DEPENDS ${CCR_PROTO_FILES} gRPC::grpc_cpp_plugin
  COMMENT "protoc --grpc_out ccr/v1/ccr.proto")
add_custom_command(
  OUTPUT ${CCR_GEN_DIR}/grpc/health/v1/health.pb.cc ${CCR_GEN_DIR}/grpc/health/v1/health.pb.h
         ${CCR_GEN_DIR}/grpc/health/v1/health.grpc.pb.cc ${CCR_GEN_DIR}/grpc/health/v1/health.grpc.pb.h
  COMMAND protobuf::protoc --cpp_out=${CCR_GEN_DIR} --grpc_out=${CCR_GEN_DIR}
          --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
          -I ${CCR_GRPC_HEALTH_PROTO_DIR} ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto
  DEPENDS ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto gRPC::grpc_cpp_plugin
  COMMENT "protoc grpc/health/v1/health.proto")
add_custom_command(
  OUTPUT ${CCR_GEN_DIR}/ccrd/config.pb.cc ${CCR_GEN_DIR}/ccrd/config.pb.h
  COMMAND protobuf::protoc --cpp_out=${CCR_GEN_DIR}/ccrd -I ${CMAKE_CURRENT_SOURCE_DIR}/config
          ${CMAKE_CURRENT_SOURCE_DIR}/config/config.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/config/config.proto
  COMMENT "protoc server/config/config.proto")
add_library(ccr_grpc_proto STATIC
  ${CCR_GEN_DIR}/ccr/v1/ccr.grpc.pb.cc
  ${CCR_GEN_DIR}/grpc/health/v1/health.pb.cc
  ${CCR_GEN_DIR}/grpc/health/v1/health.grpc.pb.cc)
target_include_directories(ccr_grpc_proto PUBLIC ${CCR_GEN_DIR})
target_link_libraries(ccr_grpc_proto PUBLIC ccr_proto gRPC::grpc++)
target_compile_options(ccr_grpc_proto PRIVATE -w)

# --- the warm-start cache: no gRPC, unit-tested on its own; its file is a
# --- protobuf message ---
add_custom_command(
  OUTPUT ${CCR_GEN_DIR}/ccrd/warm_cache_file.pb.cc ${CCR_GEN_DIR}/ccrd/warm_cache_file.pb.h
  COMMAND protobuf::protoc --cpp_out=${CCR_GEN_DIR}/ccrd -I ${CMAKE_CURRENT_SOURCE_DIR}/cache
          ${CMAKE_CURRENT_SOURCE_DIR}/cache/warm_cache_file.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cache/warm_cache_file.proto
  COMMENT "protoc server/cache/warm_cache_file.proto")
add_library(ccr_warm_cache STATIC cache/warm_cache.cpp ${CCR_GEN_DIR}/ccrd/warm_cache_file.pb.cc)
set_source_files_properties(${CCR_GEN_DIR}/ccrd/warm_cache_file.pb.cc PROPERTIES COMPILE_OPTIONS -w)
target_include_directories(ccr_warm_cache PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CCR_GEN_DIR}/ccrd)
target_link_libraries(ccr_warm_cache PUBLIC ccr_model protobuf::libprotobuf)

# --- the built-in default system: the paper's catheter pair, compiled in ---
set(CCR_DEFAULT_SYSTEM_JSON ${PROJECT_SOURCE_DIR}/tests/data/paper-supportive.json)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CCR_DEFAULT_SYSTEM_JSON})
file(READ ${CCR_DEFAULT_SYSTEM_JSON} CCR_DEFAULT_SYSTEM_TEXT)
configure_file(config/default_system.cpp.in ${CCR_GEN_DIR}/ccrd/default_system.cpp @ONLY)

# --- the web view (docs/live.md, ccrd --http): client/web/ and three.js as
# --- client/web/package-lock.json pins it (deploy/install-deps.sh runs npm ci
# --- there), compiled into ccrd as .incbin data: nothing is fetched at run time
# --- and the installed ccrd alone serves its page (web_assets.hpp says why) ---
set(CCR_WEB_DIR ${PROJECT_SOURCE_DIR}/client/web)
set(CCR_THREE_DIR ${CCR_WEB_DIR}/node_modules/three)
if(NOT EXISTS ${CCR_THREE_DIR}/build/three.module.js)
  message(FATAL_ERROR "three.js is not installed under ${CCR_WEB_DIR}/node_modules: run deploy/install-deps.sh "
                      "(it runs npm ci in client/web, as package-lock.json pins it)")
endif()
# URL path | file | content type
set(CCR_WEB_ASSETS
  "/index.html|${CCR_WEB_DIR}/index.html|text/html"
  "/ccr-view.js|${CCR_WEB_DIR}/ccr-view.js|text/javascript"
  "/vendor/three.module.js|${CCR_THREE_DIR}/build/three.module.js|text/javascript"
  "/vendor/three.core.js|${CCR_THREE_DIR}/build/three.core.js|text/javascript"
  "/vendor/addons/controls/OrbitControls.js|${CCR_THREE_DIR}/examples/jsm/controls/OrbitControls.js|text/javascript"
  "/vendor/addons/geometries/ConvexGeometry.js|${CCR_THREE_DIR}/examples/jsm/geometries/ConvexGeometry.js|text/javascript"
  "/vendor/addons/math/ConvexHull.js|${CCR_THREE_DIR}/examples/jsm/math/ConvexHull.js|text/javascript"
  "/vendor/LICENSE-three.txt|${CCR_THREE_DIR}/LICENSE|text/plain")
set(CCR_WEB_ASM "")
set(CCR_WEB_DECL "")
set(CCR_WEB_TABLE "")
set(CCR_WEB_FILES "")
set(sym_index 0)
foreach(entry IN LISTS CCR_WEB_ASSETS)
  string(REPLACE "|" ";" fields "${entry}")
  list(GET fields 0 url)
  list(GET fields 1 file)
  list(GET fields 2 type)
  if(NOT EXISTS ${file})
    message(FATAL_ERROR "web asset ${file} is missing (deploy/install-deps.sh installs three.js)")
  endif()
  list(APPEND CCR_WEB_FILES ${file})
  set(sym ccr_web_asset_${sym_index})
  # Bracket arguments: the C++ escapes below reach the file as written.
  string(CONFIGURE [=[    ".global @sym@\n@sym@:\n.incbin \"@file@\"\n.global @sym@_end\n@sym@_end:\n.byte 0\n"
]=] line @ONLY)
  string(APPEND CCR_WEB_ASM "${line}")
  string(CONFIGURE [=[extern "C" const char @sym@[], @sym@_end[];
]=] line @ONLY)
  string(APPEND CCR_WEB_DECL "${line}")
  string(CONFIGURE [=[    {"@url@", "@type@; charset=utf-8", @sym@, @sym@_end},
]=] line @ONLY)
  string(APPEND CCR_WEB_TABLE "${line}")
  math(EXPR sym_index "${sym_index} + 1")
endforeach()
configure_file(web/web_assets.cpp.in ${CCR_GEN_DIR}/ccrd/web_assets.cpp @ONLY)
# .incbin is invisible to the compiler's dependency scan: name the files.
set_source_files_properties(${CCR_GEN_DIR}/ccrd/web_assets.cpp PROPERTIES OBJECT_DEPENDS "${CCR_WEB_FILES}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/client/web/package-lock.json)

# --- the service, everything but main() (the tests reuse none of it: they
# --- start the real ccrd) ---
add_library(ccrd_core STATIC
  config/config.cpp
  engine/systems.cpp
  engine/engine.cpp
  engine/live_recordings.cpp
  rpc/metrics.cpp
  rpc/service.cpp
  rpc/service_analysis.cpp
  rpc/service_calibrate.cpp
  dds/dds_bridge.cpp
  dds/dds_igtl.cpp
  dds/dds_ros_publisher.cpp
  dds/dds_igtl_out.cpp
  web/web_live.cpp
  web/web_protocol.cpp
  web/web_server.cpp
  ${CCR_GEN_DIR}/ccrd/web_assets.cpp
  ${CCR_GEN_DIR}/ccrd/config.pb.cc
  ${CCR_GEN_DIR}/ccrd/default_system.cpp)
# Files that parse the same heavy headers compile as one unit each group
# (Boost.Beast for the web side, gRPC for the service): on the 2-core CI host
# each file alone spends most of its 20-65 s in those headers.
set_target_properties(ccrd_core PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
set_source_files_properties(web/web_live.cpp web/web_protocol.cpp web/web_server.cpp PROPERTIES UNITY_GROUP web)
set_source_files_properties(rpc/service.cpp rpc/service_analysis.cpp rpc/service_calibrate.cpp
                            PROPERTIES UNITY_GROUP grpc_service)
target_include_directories(ccrd_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CCR_GEN_DIR}/ccrd)
# json_scan.hpp (the config file gets the case files' first look) is private to the library.
target_include_directories(ccrd_core PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(ccrd_core PUBLIC
  ccr_warm_cache ccr_io ccr_model ccr_grpc_proto ccr_dds
  gRPC::grpc++ gRPC::grpc++_reflection prometheus-cpp::pull Boost::headers OpenSSL::Crypto Threads::Threads)
set_source_files_properties(${CCR_GEN_DIR}/ccrd/config.pb.cc PROPERTIES COMPILE_OPTIONS -w)
target_include_directories(ccrd_core SYSTEM PRIVATE ${OpenIGTLink_INCLUDE_DIRS})
target_link_directories(ccrd_core PUBLIC ${OpenIGTLink_LIBRARY_DIRS})
target_link_libraries(ccrd_core PUBLIC ${OpenIGTLink_LIBRARIES})

add_executable(ccrd ccrd_main.cpp)
target_link_libraries(ccrd PRIVATE ccrd_core)
