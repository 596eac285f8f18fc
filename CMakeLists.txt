cmake_minimum_required(VERSION 3.24)

# nvcc lives in the CUDA toolkit's standard location on the machines we build on; take it from there
# when the caller did not name one, so that FGN_ENABLE_CUDA=AUTO finds it without PATH changes.
if(NOT DEFINED CMAKE_CUDA_COMPILER AND NOT DEFINED ENV{CUDACXX} AND EXISTS "/usr/local/cuda/bin/nvcc")
  set(CMAKE_CUDA_COMPILER "/usr/local/cuda/bin/nvcc" CACHE FILEPATH "CUDA compiler")
endif()

project(fgn VERSION 0.1.0 DESCRIPTION "Fluid Graph Networks: learned and classical (MPS) particle fluid simulation"
        LANGUAGES C CXX)

set(FGN_ENABLE_CUDA "AUTO" CACHE STRING "Build the CUDA backend: AUTO (when nvcc is found), ON or OFF")
set_property(CACHE FGN_ENABLE_CUDA PROPERTY STRINGS AUTO ON OFF)
set(FGN_ENABLE_MPI "AUTO" CACHE STRING "Build the MPI domain decomposition: AUTO (when MPI is found), ON or OFF")
set_property(CACHE FGN_ENABLE_MPI PROPERTY STRINGS AUTO ON OFF)
option(FGN_BUILD_TESTS "Build the GoogleTest suite" ON)
option(FGN_BUILD_BENCHMARKS "Build the benchmark executables" ON)
option(FGN_CUDA_DEBUG_SYNC "Synchronise and check after every CUDA kernel launch (locates device faults)" OFF)
option(FGN_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer (host code)" OFF)
option(FGN_FUZZ "Build the libFuzzer targets of the input readers (tests/fuzz; needs Clang)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# --- CUDA ------------------------------------------------------------------------------------------
set(FGN_HAVE_CUDA OFF)
if(NOT FGN_ENABLE_CUDA STREQUAL "OFF")
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    # Turing (sm_75, GTX 16xx / RTX 20xx) through Hopper (sm_90, H100). The default path uses no
    # Hopper-only instructions; sm_90 also carries PTX so newer cards can JIT it.
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES OR CMAKE_CUDA_ARCHITECTURES STREQUAL "")
      set(CMAKE_CUDA_ARCHITECTURES "75-real;80-real;86-real;89-real;90" CACHE STRING "CUDA architectures" FORCE)
    endif()
    enable_language(CUDA)
    set(CMAKE_CUDA_STANDARD 17)
    set(CMAKE_CUDA_STANDARD_REQUIRED ON)
    find_package(CUDAToolkit REQUIRED)
    set(FGN_HAVE_CUDA ON)
  elseif(FGN_ENABLE_CUDA STREQUAL "ON")
    message(FATAL_ERROR "FGN_ENABLE_CUDA=ON but no CUDA compiler (nvcc) was found; set CMAKE_CUDA_COMPILER")
  endif()
endif()
message(STATUS "fgn: CUDA backend ${FGN_HAVE_CUDA} (architectures: ${CMAKE_CUDA_ARCHITECTURES})")

# --- dependencies (system packages only) -----------------------------------------------------------
# --- MPI -------------------------------------------------------------------------------------------
set(FGN_HAVE_MPI OFF)
if(NOT FGN_ENABLE_MPI STREQUAL "OFF")
  find_package(MPI COMPONENTS CXX QUIET)
  if(MPI_CXX_FOUND)
    set(FGN_HAVE_MPI ON)
  elseif(FGN_ENABLE_MPI STREQUAL "ON")
    message(FATAL_ERROR "FGN_ENABLE_MPI=ON but no MPI was found (Debian: apt-get install libopenmpi-dev openmpi-bin)")
  endif()
endif()
message(STATUS "fgn: MPI ${FGN_HAVE_MPI}")

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 CONFIG QUIET)
if(NOT CLI11_FOUND)
  find_path(CLI11_INCLUDE_DIR CLI/CLI.hpp REQUIRED)
  add_library(CLI11::CLI11 INTERFACE IMPORTED)
  target_include_directories(CLI11::CLI11 INTERFACE ${CLI11_INCLUDE_DIR})
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# --- warnings and floating-point model -------------------------------------------------------------
# -ffp-contract=off: the CPU backend must not fuse a*b+c where the CUDA backend does not (and vice
# versa; device code uses explicit _rn intrinsics where it matters), so integer results that depend
# on float comparisons (neighbour lists) agree exactly between backends.
add_library(fgn_options INTERFACE)
target_compile_options(fgn_options INTERFACE
  $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wpedantic -Wshadow -ffp-contract=off>
  # .cu files include the shared headers whose CPU loops carry OpenMP pragmas; nvcc host passes do not
  # run those loops, so the pragmas are ignored there.
  $<$<COMPILE_LANGUAGE:CUDA>:--expt-relaxed-constexpr -Xcompiler=-Wall,-Wno-unknown-pragmas,-ffp-contract=off>)
if(FGN_SANITIZE)
  target_compile_options(fgn_options INTERFACE
    $<$<COMPILE_LANGUAGE:CXX>:-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined>)
  target_link_options(fgn_options INTERFACE -fsanitize=address,undefined)
endif()
if(FGN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "FGN_FUZZ needs Clang for libFuzzer: configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  # Coverage instrumentation of the library, so that the fuzzers are guided through the readers.
  target_compile_options(fgn_options INTERFACE $<$<COMPILE_LANGUAGE:CXX>:-fsanitize=fuzzer-no-link>)
endif()

# --- the library ----------------------------------------------------------------------------------
file(GLOB FGN_HOST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/host/*.cpp)
list(FILTER FGN_HOST_SOURCES EXCLUDE REGEX ".*/host/(cuda_stub|communicator_mpi|communicator_serial)\\.cpp$")
add_library(fgn_core STATIC ${FGN_HOST_SOURCES})
if(FGN_HAVE_MPI)
  target_sources(fgn_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host/communicator_mpi.cpp)
  target_compile_definitions(fgn_core PUBLIC FGN_HAVE_MPI=1)
  target_link_libraries(fgn_core PUBLIC MPI::MPI_CXX)
else()
  target_sources(fgn_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host/communicator_serial.cpp)
endif()
if(FGN_HAVE_CUDA)
  file(GLOB FGN_CUDA_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cuda/*.cu)
  target_sources(fgn_core PRIVATE ${FGN_CUDA_SOURCES})
  target_compile_definitions(fgn_core PUBLIC FGN_HAVE_CUDA=1)
  target_link_libraries(fgn_core PUBLIC CUDA::cudart_static)
  set_target_properties(fgn_core PROPERTIES CUDA_RUNTIME_LIBRARY Static)
  if(FGN_CUDA_DEBUG_SYNC)
    target_compile_definitions(fgn_core PRIVATE FGN_CUDA_DEBUG_SYNC=1)
  endif()
else()
  target_sources(fgn_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host/cuda_stub.cpp)
endif()
target_include_directories(fgn_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                    PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host ${CMAKE_CURRENT_SOURCE_DIR}/cuda)
target_include_directories(fgn_core SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
target_compile_definitions(fgn_core PRIVATE ${HDF5_DEFINITIONS}
  FGN_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}" FGN_BUILD_TYPE="$<CONFIG>")
target_link_libraries(fgn_core
  PUBLIC fgn_options OpenMP::OpenMP_CXX
  PRIVATE ${HDF5_C_LIBRARIES} ZLIB::ZLIB nlohmann_json::nlohmann_json Eigen3::Eigen)

# git commit for run records and benchmark reports, looked up at every build (not only when
# configuring): generated/fgn_git_commit.h, rewritten only when the commit changes.
set(FGN_GIT_COMMIT_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/fgn_git_commit.h)
add_custom_target(fgn_git_commit
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR} -DOUT=${FGN_GIT_COMMIT_HEADER}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/git_commit.cmake
  BYPRODUCTS ${FGN_GIT_COMMIT_HEADER}
  COMMENT "fgn: the source tree's git commit")
add_dependencies(fgn_core fgn_git_commit)
target_include_directories(fgn_core PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)

# --- benchmark harness (fgn bench; bench/harness) --------------------------------------------------
file(GLOB FGN_HARNESS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/harness/*.cpp)
add_library(fgn_bench_harness STATIC ${FGN_HARNESS_SOURCES})
target_link_libraries(fgn_bench_harness PUBLIC fgn_core nlohmann_json::nlohmann_json)
target_include_directories(fgn_bench_harness PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/bench
                           PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host)

# --- command-line tool ------------------------------------------------------------------------------
file(GLOB FGN_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/host/cli/*.cpp)
add_executable(fgn ${FGN_CLI_SOURCES})
target_link_libraries(fgn PRIVATE fgn_core fgn_bench_harness CLI11::CLI11 nlohmann_json::nlohmann_json)
target_include_directories(fgn PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host)

# --- tests and benchmarks -------------------------------------------------------------------------
if(FGN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FGN_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
