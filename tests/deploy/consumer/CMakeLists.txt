# A project outside the ccr tree that uses an installed ccr the way a lab's
# own tool would: find_package(ccr), link ccr::io, solve a case file.
cmake_minimum_required(VERSION 3.25)
project(ccr_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(ccr 0.1 REQUIRED)
add_executable(ccr_consumer main.cpp)
target_link_libraries(ccr_consumer PRIVATE ccr::io)
