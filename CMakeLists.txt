cmake_minimum_required(VERSION 3.20)
project(cohort VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(COHORT_BUILD_TESTS "Build the GoogleTest suite" ON)
option(COHORT_BUILD_BENCHMARKS "Build the Google Benchmark programs in bench/" OFF)

# where the OpenSim reference data lives (../shared next to the repository)
set(COHORT_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "folder holding reference/opensim")

add_compile_options(-Wall -Wextra)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(PUGIXML REQUIRED IMPORTED_TARGET pugixml)
find_package(fmt REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(Ceres REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(SUNDIALS REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(OpenMP REQUIRED)

# model/: what a body is (no solver libraries, no files of trials)
file(GLOB COHORT_MODEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/model/*.cpp)
add_library(cohort_model STATIC ${COHORT_MODEL_SOURCES})
target_include_directories(cohort_model PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(cohort_model PUBLIC Eigen3::Eigen PkgConfig::PUGIXML fmt::fmt)

# solvers/: one file per stage algorithm
file(GLOB COHORT_SOLVERS_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/solvers/*.cpp)
if(COHORT_SOLVERS_SOURCES)
  add_library(cohort_solvers STATIC ${COHORT_SOLVERS_SOURCES})
else()
  add_library(cohort_solvers INTERFACE)
endif()
target_link_libraries(cohort_solvers INTERFACE cohort_model)
if(COHORT_SOLVERS_SOURCES)
  # solver libraries appear only here (DESIGN.md §1)
  target_link_libraries(cohort_solvers PUBLIC cohort_model PRIVATE Ceres::ceres PkgConfig::IPOPT
                        SUNDIALS::cvode SUNDIALS::nvecserial)
endif()

# pipeline/: file formats, manifest, scheduler, store, command line
file(GLOB COHORT_PIPELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/pipeline/*.cpp)
add_library(cohort_pipeline STATIC ${COHORT_PIPELINE_SOURCES})
target_link_libraries(cohort_pipeline PUBLIC cohort_solvers cohort_model CLI11::CLI11 SQLite::SQLite3
                      tomlplusplus::tomlplusplus OpenMP::OpenMP_CXX)
target_compile_definitions(cohort_pipeline PUBLIC COHORT_VERSION="${PROJECT_VERSION}")

add_executable(cohort app/main.cpp)
target_link_libraries(cohort PRIVATE cohort_pipeline)
install(TARGETS cohort RUNTIME DESTINATION bin)

if(COHORT_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  foreach(area model pipeline solvers)
    file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/${area}/*_test.cpp)
    if(_tests)
      add_executable(${area}_tests ${_tests} ${CMAKE_SOURCE_DIR}/tests/test_support.cpp)
      target_link_libraries(${area}_tests PRIVATE cohort_pipeline GTest::gtest GTest::gtest_main)
      target_compile_definitions(${area}_tests PRIVATE
        COHORT_SHARED_DIR="${COHORT_SHARED_DIR}"
        COHORT_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
        COHORT_BINARY="$<TARGET_FILE:cohort>")
      add_dependencies(${area}_tests cohort)
      gtest_discover_tests(${area}_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
    endif()
  endforeach()
endif()

if(COHORT_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*_bench.cpp)
  foreach(b ${_benches})
    get_filename_component(_name ${b} NAME_WE)
    add_executable(${_name} ${b})
    target_link_libraries(${_name} PRIVATE cohort_pipeline benchmark::benchmark)
    target_compile_definitions(${_name} PRIVATE COHORT_SHARED_DIR="${COHORT_SHARED_DIR}")
  endforeach()
endif()
