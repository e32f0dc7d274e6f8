# C and C++ robot programs using the latticedb client (predict: round trips to the daemon;
# local: predictions in the program's own process on the daemon's snapshot): copy this folder.
#   cargo build --release -p latticedb-c        # builds liblatticedb_c.{so,a} in target/release
#   cmake -S clients/c/examples -B build -DLATTICEDB_LIB_DIR=$PWD/target/release
#   cmake --build build && ./build/predict grasp-2d-12 0.01,0.0
# LATTICEDB_STATIC=ON links the static library instead of the shared one.
cmake_minimum_required(VERSION 3.16)
project(latticedb_examples C CXX)

set(LATTICEDB_INCLUDE_DIR "${CMAKE_CURRENT_LIST_DIR}/../include" CACHE PATH "latticedb.h and latticedb.hpp")
set(LATTICEDB_LIB_DIR "" CACHE PATH "where cargo put liblatticedb_c (target/release or target/debug)")
option(LATTICEDB_STATIC "link liblatticedb_c.a instead of liblatticedb_c.so" OFF)
if(NOT LATTICEDB_LIB_DIR)
  message(FATAL_ERROR "set -DLATTICEDB_LIB_DIR to the folder holding liblatticedb_c")
endif()

find_package(Threads REQUIRED)
if(LATTICEDB_STATIC)
  add_library(latticedb STATIC IMPORTED)
  set_target_properties(latticedb PROPERTIES IMPORTED_LOCATION "${LATTICEDB_LIB_DIR}/liblatticedb_c.a")
  # What a Rust static library needs from the system.
  set_property(TARGET latticedb PROPERTY INTERFACE_LINK_LIBRARIES Threads::Threads ${CMAKE_DL_LIBS} m rt)
else()
  add_library(latticedb SHARED IMPORTED)
  set_target_properties(latticedb PROPERTIES IMPORTED_LOCATION "${LATTICEDB_LIB_DIR}/liblatticedb_c.so")
endif()
set_property(TARGET latticedb PROPERTY INTERFACE_INCLUDE_DIRECTORIES "${LATTICEDB_INCLUDE_DIR}")

add_executable(predict predict.c)
target_link_libraries(predict PRIVATE latticedb)
set_property(TARGET predict PROPERTY C_STANDARD 99)

add_executable(local local.c)
target_link_libraries(local PRIVATE latticedb)
set_property(TARGET local PROPERTY C_STANDARD 99)

add_executable(predict_cpp predict.cpp)
target_link_libraries(predict_cpp PRIVATE latticedb)
set_property(TARGET predict_cpp PROPERTY CXX_STANDARD 17)

if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 10)
  add_executable(predict_cpp20 predict.cpp)
  target_link_libraries(predict_cpp20 PRIVATE latticedb)
  set_property(TARGET predict_cpp20 PROPERTY CXX_STANDARD 20)
endif()
