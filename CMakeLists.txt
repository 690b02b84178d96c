cmake_minimum_required(VERSION 3.18)
project(criticvla VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

find_package(Eigen3 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SUMO REQUIRED)
find_package(box2d REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(SQLite3 REQUIRED)
find_package(cppzmq REQUIRED)
find_package(Threads REQUIRED)
find_package(GTest REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(Torch REQUIRED)  # libtorch 1.13 (Debian libtorch-dev), CPU
find_package(HDF5 REQUIRED COMPONENTS C)  # CriticDrive files (libhdf5-dev, serial)
find_package(Boost REQUIRED)  # Boost.Beast, header-only (libboost-dev): the remote agent's WebSocket
find_package(msgpack REQUIRED CONFIG)  # msgpack-cxx (libmsgpack-cxx-dev): target msgpackc-cxx

# One static library per module; each module's sources are the .cc files of its folder
# (recursively), less the subfolders named after EXCLUDE (those are modules of their own).
function(cvla_module name dir)
  cmake_parse_arguments(M "" "" "EXCLUDE" ${ARGN})
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${dir}/*.cc)
  foreach(ex ${M_EXCLUDE})
    list(FILTER srcs EXCLUDE REGEX "^${CMAKE_SOURCE_DIR}/${ex}/")
  endforeach()
  if(srcs)
    add_library(${name} STATIC ${srcs})
    target_include_directories(${name} PUBLIC ${CMAKE_SOURCE_DIR})
    target_link_libraries(${name} PUBLIC ${M_UNPARSED_ARGUMENTS})
  else()  # a module with headers only so far
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${CMAKE_SOURCE_DIR})
    target_link_libraries(${name} INTERFACE ${M_UNPARSED_ARGUMENTS})
  endif()
endfunction()

cvla_module(cvla_core core Eigen3::Eigen fmt::fmt nlohmann_json::nlohmann_json)
# Only this one generated file changes with the commit, so a new commit rebuilds one TU. It is
# written at configure time and refreshed at every build (records name the code that made them;
# a configure-time string went stale as soon as the tree moved on without a cmake re-run).
set(CVLA_VERSION_SRC ${CMAKE_SOURCE_DIR})
set(CVLA_VERSION_IN ${CMAKE_SOURCE_DIR}/core/version.cc.in)
set(CVLA_VERSION_OUT ${CMAKE_BINARY_DIR}/generated/version.cc)
include(cmake/git_version.cmake)
target_sources(cvla_core PRIVATE ${CVLA_VERSION_OUT})
add_custom_target(cvla_git_version
  COMMAND ${CMAKE_COMMAND} -DCVLA_VERSION_SRC=${CVLA_VERSION_SRC} -DCVLA_VERSION_IN=${CVLA_VERSION_IN}
          -DCVLA_VERSION_OUT=${CVLA_VERSION_OUT} -DPROJECT_VERSION=${PROJECT_VERSION}
          -P ${CMAKE_SOURCE_DIR}/cmake/git_version.cmake
  BYPRODUCTS ${CVLA_VERSION_OUT}
  VERBATIM)
add_dependencies(cvla_core cvla_git_version)
cvla_module(cvla_sim sim cvla_core SUMO::libsumocpp box2d::box2d opencv_core opencv_imgproc
  opencv_imgcodecs)
cvla_module(cvla_scenarios scenarios cvla_sim cvla_core tomlplusplus::tomlplusplus)
# engine/model (the libtorch model) is its own module, so only its few TUs pay libtorch's
# compile cost (~20 s and 1.1 GB each).
# engine/dataset (HDF5 files) and engine/train (torch training loops) likewise.
cvla_module(cvla_engine engine cvla_core EXCLUDE engine/model engine/dataset engine/train engine/remote)
cvla_module(cvla_model engine/model cvla_engine cvla_core "${TORCH_LIBRARIES}")
# The lean inference path's two compute TUs (engine/model/lean/{ops,lean}.cc) are built for this
# machine's vector units: Eigen's GEMM is 2-3x faster with AVX2/AVX-512 than with the SSE2
# baseline. The binary then needs a CPU like the build machine's: -DCVLA_LEAN_ARCH=x86-64-v3 (AVX2)
# for a wider one, "" for the baseline.
set(CVLA_LEAN_ARCH "native" CACHE STRING "-march= of the lean path's compute TUs (empty: the compiler's default)")
if(CVLA_LEAN_ARCH)
  set_source_files_properties(${CMAKE_SOURCE_DIR}/engine/model/lean/ops.cc ${CMAKE_SOURCE_DIR}/engine/model/lean/lean.cc
    PROPERTIES COMPILE_OPTIONS "-march=${CVLA_LEAN_ARCH}")
endif()
cvla_module(cvla_dataset engine/dataset cvla_engine cvla_core hdf5::hdf5)
# engine/remote: the `remote` agent (a policy server's client, docs/remote_policy.md). Beast and
# msgpack stay private: remote_agent.h, all the app includes, needs neither.
cvla_module(cvla_remote engine/remote cvla_engine cvla_core Threads::Threads)
target_link_libraries(cvla_remote PRIVATE Boost::boost msgpackc-cxx)
cvla_module(cvla_train engine/train cvla_model cvla_engine cvla_core "${TORCH_LIBRARIES}")
# pipeline/ (models build: the recipe and its steps) runs the binary's commands as processes.
cvla_module(cvla_pipeline pipeline cvla_dataset cvla_engine cvla_core tomlplusplus::tomlplusplus)
cvla_module(cvla_results results cvla_core SQLite::SQLite3)
# The coordinator <-> worker wire (messages, the job identity, the Link and its ZeroMQ skin).
cvla_module(cvla_protocol protocol cvla_core cppzmq)
cvla_module(cvla_coordinator coordinator cvla_protocol cvla_results cvla_core cppzmq Threads::Threads
  tomlplusplus::tomlplusplus)
cvla_module(cvla_worker worker cvla_protocol cvla_dataset cvla_scenarios cvla_engine cvla_sim cvla_core cppzmq
  Threads::Threads)
cvla_module(cvla_web web cvla_results cvla_core)
cvla_module(cvla_bench bench cvla_worker cvla_scenarios cvla_engine cvla_sim cvla_web cvla_results
  cvla_core)

add_executable(criticvla apps/main.cc)
file(GLOB app_srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/cmd_*.cc)
target_sources(criticvla PRIVATE ${app_srcs})
target_link_libraries(criticvla PRIVATE cvla_pipeline cvla_bench cvla_coordinator cvla_worker cvla_web cvla_results
  cvla_scenarios cvla_train cvla_remote cvla_model cvla_dataset cvla_engine cvla_sim cvla_core CLI11::CLI11)

enable_testing()
# The Python the remote tests run servers with: Debian's, where python3-websockets/-msgpack/-numpy
# live (a python3 earlier in PATH, e.g. pyenv's, lacks them).
if(EXISTS /usr/bin/python3)
  set(CVLA_PYTHON /usr/bin/python3 CACHE FILEPATH "Python 3 for the remote-policy tests")
else()
  find_program(CVLA_PYTHON python3)
endif()
include(GoogleTest)
# One test binary per module folder under tests/.
function(cvla_tests module)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/${module}/*.cc)
  if(srcs)
    add_executable(test_${module} ${srcs})
    target_link_libraries(test_${module} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
    target_compile_definitions(test_${module} PRIVATE
      CVLA_BINARY="$<TARGET_FILE:criticvla>" CVLA_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
    if(module STREQUAL "apps" OR module STREQUAL "coordinator" OR module STREQUAL "web" OR module STREQUAL "dataset"
       OR module STREQUAL "train" OR module STREQUAL "slurm" OR module STREQUAL "remote" OR module STREQUAL "pipeline")
      add_dependencies(test_${module} criticvla)  # these tests start the binary
    endif()
    set(props TIMEOUT 600)
    if(module STREQUAL "slurm")
      list(APPEND props LABELS slurm)  # ctest -L slurm: each starts its own one-node Slurm cluster
    endif()
    gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES ${props})
  endif()
endfunction()
cvla_tests(core cvla_core)
cvla_tests(sim cvla_sim cvla_core)
cvla_tests(scenarios cvla_worker cvla_scenarios cvla_engine cvla_sim cvla_core)
cvla_tests(engine cvla_engine cvla_core)
cvla_tests(model cvla_model cvla_engine cvla_core)
cvla_tests(dataset cvla_dataset cvla_worker cvla_scenarios cvla_engine cvla_sim cvla_core)
cvla_tests(train cvla_train cvla_model cvla_engine cvla_core)
cvla_tests(pipeline cvla_pipeline cvla_model cvla_dataset cvla_engine cvla_core)
cvla_tests(results cvla_results cvla_core)
cvla_tests(protocol cvla_protocol cvla_core)
cvla_tests(coordinator cvla_coordinator cvla_worker cvla_results cvla_scenarios cvla_engine cvla_sim
  cvla_core)
cvla_tests(web cvla_web cvla_results cvla_core)
cvla_tests(apps cvla_core)
cvla_tests(slurm cvla_results cvla_core)
cvla_tests(remote cvla_remote cvla_results cvla_engine cvla_core Boost::boost msgpackc-cxx)
if(TARGET test_remote)
  target_compile_definitions(test_remote PRIVATE CVLA_PYTHON="${CVLA_PYTHON}")
endif()
