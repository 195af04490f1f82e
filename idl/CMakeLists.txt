# The DDS types (Cyclone DDS 0.10.2 C API, Debian's cyclonedds-dev; idlc from
# cyclonedds-tools), generated at build time into ONE static library,
# ccr_dds_types: idlc_generate makes INTERFACE libraries whose generated .c
# would otherwise be compiled into every target that links them.
#   ccr/ccr.idl    the bridge's own topics, with XTypes type information
#   ros2/ros2.idl  the ROS 2 messages, without it (idlc -t), as rmw_cyclonedds
#                  registers them: a ROS 2 node matches by type name alone
idlc_generate(TARGET ccr_dds_idl FILES ${CMAKE_CURRENT_SOURCE_DIR}/ccr/ccr.idl)
idlc_generate(TARGET ccr_ros2_idl FILES ${CMAKE_CURRENT_SOURCE_DIR}/ros2/ros2.idl NO_TYPE_INFO)
# Linked PRIVATE: their generated sources are compiled here, once; consumers
# get only the headers' folder and the library.
add_library(ccr_dds_types STATIC)
target_link_libraries(ccr_dds_types PRIVATE ccr_dds_idl ccr_ros2_idl PUBLIC CycloneDDS::ddsc)
target_include_directories(ccr_dds_types PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
# Generated code is not ours to warn about.
target_compile_options(ccr_dds_types PRIVATE -w)

# --- ccr_dds (idl/ccr_dds/): the RAII wrappers of Cyclone's C API, the topic
# --- names with their QoS and the sample conversions that ccrd's bridge, the
# --- DDS tools of client/ and the tests share ---
add_library(ccr_dds STATIC ccr_dds/dds_convert.cpp ccr_dds/dds_ros_scene.cpp)
target_include_directories(ccr_dds PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ccr_dds PUBLIC ccr_dds_types ccr_io ccr_model)
