# Clients of ccrd: the C++ client library (ccr::Client), the remote mode of
# the `ccr` command line (`ccr --server HOST:PORT ...`), the load generator
# ccr-load and the Python example's stubs. The gRPC code comes from
# server/CMakeLists.txt (ccr_grpc_proto).

# Imported targets are scoped to the directory that found them.
find_package(gRPC CONFIG REQUIRED)
set(CCR_GRPC_HEALTH_PROTO_DIR /usr/share/grpc-proto)

# What both front ends of `ccr` share: the command-line splitting and the
# analysis commands' JSON (in-process and --server print the same bytes).
add_library(ccr_cli STATIC cli_args.cpp analysis_json.cpp)
target_include_directories(ccr_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ccr_cli PUBLIC ccr_model)

add_library(ccr_client STATIC ccr_client.cpp ik_batch.cpp workspace_split.cpp)
target_include_directories(ccr_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ccr_client PUBLIC ccr_grpc_proto ccr_io gRPC::grpc++)
# One unit: its three files spend most of their compile in the same gRPC headers.
set_target_properties(ccr_client PROPERTIES UNITY_BUILD ON)

# The `ccr` target is defined at the top level; its --server mode lives here.
target_sources(ccr PRIVATE remote.cpp case_template.cpp)
target_link_libraries(ccr PRIVATE ccr_client ccr_cli)

add_executable(ccr-load ccr_load.cpp)
target_link_libraries(ccr-load PRIVATE ccr_client Threads::Threads)

# Python stubs for client/python/ (Debian's python3-grpcio). Debian 12's
# python3-grpc-tools is 1.14 with an embedded protoc 3.5 that knows no
# proto3 `optional` and emits code the 4.21 Python runtime refuses, so the
# stubs come from the system protoc 3.21 and protobuf-compiler-grpc's
# grpc_python_plugin 1.51 instead (the same versions as python3-grpcio).
find_program(CCR_GRPC_PYTHON_PLUGIN grpc_python_plugin)
set(CCR_PYTHON_OUT ${PROJECT_BINARY_DIR}/python)
if(CCR_GRPC_PYTHON_PLUGIN)
  file(MAKE_DIRECTORY ${CCR_PYTHON_OUT})
  add_custom_command(
    OUTPUT ${CCR_PYTHON_OUT}/ccr/v1/ccr_pb2.py ${CCR_PYTHON_OUT}/ccr/v1/ccr_pb2_grpc.py
           ${CCR_PYTHON_OUT}/health_pb2.py ${CCR_PYTHON_OUT}/health_pb2_grpc.py
           ${CCR_PYTHON_OUT}/reflection_pb2.py ${CCR_PYTHON_OUT}/reflection_pb2_grpc.py
    COMMAND protobuf::protoc -I ${CCR_PROTO_DIR} --python_out=${CCR_PYTHON_OUT} --grpc_python_out=${CCR_PYTHON_OUT}
            --plugin=protoc-gen-grpc_python=${CCR_GRPC_PYTHON_PLUGIN} ${CCR_PROTO_FILES}
    # health.proto compiled from its own folder: a top-level health_pb2
    # module, so it does not shadow the installed `grpc` package.
    COMMAND protobuf::protoc -I ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1 --python_out=${CCR_PYTHON_OUT}
            --grpc_python_out=${CCR_PYTHON_OUT} --plugin=protoc-gen-grpc_python=${CCR_GRPC_PYTHON_PLUGIN}
            ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto
    # The reflection service (v1alpha in gRPC 1.51), for clients that list
    # what a server offers; the tests use it.
    COMMAND protobuf::protoc -I ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/reflection/v1alpha --python_out=${CCR_PYTHON_OUT}
            --grpc_python_out=${CCR_PYTHON_OUT} --plugin=protoc-gen-grpc_python=${CCR_GRPC_PYTHON_PLUGIN}
            ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/reflection/v1alpha/reflection.proto
    DEPENDS ${CCR_PROTO_FILES} ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto
            ${CCR_GRPC_HEALTH_PROTO_DIR}/grpc/reflection/v1alpha/reflection.proto
    COMMENT "Python stubs of ccr/v1/ccr.proto, grpc/health/v1/health.proto, grpc/reflection/v1alpha/reflection.proto")
  add_custom_target(ccr_python_stubs ALL
    DEPENDS ${CCR_PYTHON_OUT}/ccr/v1/ccr_pb2.py ${CCR_PYTHON_OUT}/health_pb2.py ${CCR_PYTHON_OUT}/reflection_pb2.py)
else()
  message(STATUS "grpc_python_plugin not found (protobuf-compiler-grpc): no Python stubs")
endif()

# --- DDS tools (docs/live.md): `ccr dds-echo`, the simulated driver and tracker.
# The simulators start from ccrd's built-in default system (compiled in).
target_sources(ccr PRIVATE dds_echo.cpp)
# `ccr record` writes ccrd's recording lines (server/engine/live_recordings)
# and starts, as the simulators do, from the built-in default system.
target_sources(ccr PRIVATE ccr_record.cpp ${PROJECT_SOURCE_DIR}/server/engine/live_recordings.cpp
                           ${CCR_GEN_DIR}/ccrd/default_system.cpp)
target_include_directories(ccr PRIVATE ${PROJECT_SOURCE_DIR}/server)
target_link_libraries(ccr PRIVATE ccr_dds)
foreach(tool ccr-sim-driver ccr-sim-tracker)
  string(REPLACE "-" "_" source ${tool})
  add_executable(${tool} ${source}.cpp ${CCR_GEN_DIR}/ccrd/default_system.cpp)
  target_link_libraries(${tool} PRIVATE ccr_dds ccr_cli ccr_io ccr_model Threads::Threads)
endforeach()
# The simulated tracker can also be an OpenIGTLink server (libopenigtlink-dev).
find_package(OpenIGTLink REQUIRED)
target_include_directories(ccr-sim-tracker SYSTEM PRIVATE ${OpenIGTLink_INCLUDE_DIRS})
target_link_directories(ccr-sim-tracker PRIVATE ${OpenIGTLink_LIBRARY_DIRS})
target_link_libraries(ccr-sim-tracker PRIVATE ${OpenIGTLink_LIBRARIES})
