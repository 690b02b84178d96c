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
cvla_module(cvla_engine engine cvla_core EXCLUDE engine/model engine/dataset engine/train)
cvla_module(cvla_model engine/model cvla_engine cvla_core "${TORCH_LIBRARIES}")
cvla_module(cvla_dataset engine/dataset cvla_engine cvla_core hdf5::hdf5)
cvla_module(cvla_train engine/train cvla_model cvla_engine cvla_core "${TORCH_LIBRARIES}")
# pipeline/ (models build: the recipe and its steps) runs the binary's commands as processes.
cvla_module(cvla_pipeline pipeline cvla_dataset cvla_engine cvla_core tomlplusplus::tomlplusplus)
cvla_module(cvla_results results cvla_core SQLite::SQLite3)
cvla_module(cvla_coordinator coordinator cvla_results cvla_core cppzmq Threads::Threads
  tomlplusplus::tomlplusplus)
cvla_module(cvla_worker worker cvla_dataset cvla_scenarios cvla_engine cvla_sim cvla_core cppzmq Threads::Threads)
cvla_module(cvla_web web cvla_results cvla_core)
cvla_module(cvla_bench bench cvla_worker cvla_scenarios cvla_engine cvla_sim cvla_web cvla_results
  cvla_core)

add_executable(criticvla apps/main.cc)
file(GLOB app_srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/cmd_*.cc)
target_sources(criticvla PRIVATE ${app_srcs})
target_link_libraries(criticvla PRIVATE cvla_pipeline cvla_bench cvla_coordinator cvla_worker cvla_web cvla_results
  cvla_scenarios cvla_train cvla_model cvla_dataset cvla_engine cvla_sim cvla_core CLI11::CLI11)

enable_testing()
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
       OR module STREQUAL "train" OR module STREQUAL "pipeline")
      add_dependencies(test_${module} criticvla)  # these tests start the binary
    endif()
    gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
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
cvla_tests(coordinator cvla_coordinator cvla_worker cvla_results cvla_scenarios cvla_engine cvla_sim
  cvla_core)
cvla_tests(web cvla_web cvla_results cvla_core)
cvla_tests(apps cvla_core)

