cmake_minimum_required(VERSION 3.25)
project(scfl VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# The instruction set is pinned, never the build machine's: the same seed gives the same bytes on
# every machine that runs the binaries (a wider ISA changes Eigen's packets and the float32
# results: with -march=native an AVX-512 machine and an AVX2 one disagree in the last bits).
# x86-64-v3 = AVX2 + FMA (every x86-64 server CPU since about 2015); the binaries refuse to start,
# naming the reason, on a CPU without it (core/common/cpu_check.cc). SCFL_ARCH=x86-64-v2 builds for
# older CPUs (other bytes, the same statistics); SCFL_ARCH=native is the build machine's CPU
# (fastest, bytes of that CPU only).
set(SCFL_ARCH "x86-64-v3" CACHE STRING "-march of every target: x86-64-v3 (default), x86-64-v2, native")
# libFuzzer harnesses (tests/fuzz, docs/reliability.md): needs clang; the `fuzz` preset sets it up.
option(SCFL_FUZZ "Build the fuzz harnesses with libFuzzer (clang, ASan, UBSan)" OFF)
# The networks' scalar (core/nn/types.h): float32 by default (SPEC: networks may use float32; the
# network model and KPIs stay double). `double` builds the same tree in double precision, which
# the finite-difference and identity tests check to tight tolerances (the `double` preset, ctest).
set(SCFL_SCALAR "float" CACHE STRING "Scalar type of the neural networks: float or double")
set_property(CACHE SCFL_SCALAR PROPERTY STRINGS float double)
if(SCFL_SCALAR STREQUAL "double")
  add_compile_definitions(SCFL_SCALAR_DOUBLE=1)
elseif(NOT SCFL_SCALAR STREQUAL "float")
  message(FATAL_ERROR "SCFL_SCALAR must be float or double, not '${SCFL_SCALAR}'")
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(SCFL_ARCH)
  add_compile_options(-march=${SCFL_ARCH})
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

# Every dependency comes from Debian packages (scripts/install-deps.sh); nothing is fetched.
find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(yaml-cpp CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(GTest CONFIG REQUIRED)
find_package(benchmark CONFIG REQUIRED)

include(CTest)
include(GoogleTest)

# scfl_module(NAME [DEPS ...]): the library scfl_NAME from core/NAME/*.cc.
# Sources are globbed, so adding a file to a module needs no CMake edit.
function(scfl_module name)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  file(GLOB srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/core/${name}/*.cc)
  if(srcs)
    add_library(scfl_${name} STATIC ${srcs})
    target_include_directories(scfl_${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(scfl_${name} PUBLIC ${ARG_DEPS})
  else()
    add_library(scfl_${name} INTERFACE)
    target_include_directories(scfl_${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(scfl_${name} INTERFACE ${ARG_DEPS})
  endif()
endfunction()

include(cmake/version.cmake)

set(SCFL_ABSL absl::status absl::statusor absl::strings absl::str_format)

find_package(Threads REQUIRED)
scfl_module(common DEPS absl::status absl::strings Threads::Threads)
scfl_module(env DEPS scfl_common Eigen3::Eigen ${SCFL_ABSL})
scfl_module(nn DEPS scfl_common Eigen3::Eigen ${SCFL_ABSL})
scfl_module(rl DEPS scfl_nn)
scfl_module(align DEPS scfl_nn)
scfl_module(baselines DEPS scfl_rl scfl_align scfl_env)
scfl_module(experiment DEPS scfl_env scfl_rl scfl_align scfl_baselines scfl_version yaml-cpp
            nlohmann_json::nlohmann_json)

add_subdirectory(protos)
add_subdirectory(services)
add_subdirectory(cli)
add_subdirectory(clients/python)
add_subdirectory(bench)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
