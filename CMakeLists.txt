cmake_minimum_required(VERSION 3.20)
project(tessera VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 compiles a C test program

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TESSERA_BUILD_TESTS "Build the unit and integration tests" ON)
option(TESSERA_BUILD_BENCHMARKS "Build the micro-benchmarks (Release)" OFF)
option(TESSERA_ONLY_RUNTIME "Build only tessera_runtime and its tests (for the TSan job)" OFF)
set(TESSERA_SANITIZE "" CACHE STRING
    "Sanitizers, comma-separated: address, undefined, thread (thread alone; empty: none)")
option(TESSERA_WERROR "Treat warnings as errors" OFF)
option(TESSERA_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; with ASan and UBSan)" OFF)

add_library(tessera_warnings INTERFACE)
target_compile_options(tessera_warnings INTERFACE -Wall -Wextra -Wpedantic -Wno-unused-parameter
                       $<$<BOOL:${TESSERA_WERROR}>:-Werror>)

if(TESSERA_SANITIZE)
  # A comma-separated list: "address,undefined" is the memory-error job (scripts/test.sh),
  # "thread" the data-race one (ThreadSanitizer excludes the other two).
  string(REPLACE "," ";" _sanitizers "${TESSERA_SANITIZE}")
  list(REMOVE_DUPLICATES _sanitizers)
  foreach(_s IN LISTS _sanitizers)
    if(NOT _s MATCHES "^(address|undefined|thread)$")
      message(FATAL_ERROR "TESSERA_SANITIZE=${TESSERA_SANITIZE}: '${_s}'; expected a comma-separated list of address, undefined and thread")
    endif()
  endforeach()
  list(LENGTH _sanitizers _count)
  if("thread" IN_LIST _sanitizers AND _count GREATER 1)
    message(FATAL_ERROR "TESSERA_SANITIZE=${TESSERA_SANITIZE}: thread cannot be combined with address or undefined; expected thread alone")
  endif()
  string(REPLACE ";" "," _flag "${_sanitizers}")
  add_compile_options(-fsanitize=${_flag} -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=${_flag})
  if("undefined" IN_LIST _sanitizers)
    # Undefined behaviour fails the test that hits it, instead of a message among its output.
    add_compile_options(-fno-sanitize-recover=undefined)
    add_link_options(-fno-sanitize-recover=undefined)
  endif()
endif()

if(TESSERA_FUZZ)
  # Every library is built with the fuzzer's coverage and the memory-error and undefined-behaviour
  # sanitizers (fatal); the fuzz targets add libFuzzer's main (tests/fuzz/CMakeLists.txt).
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TESSERA_FUZZ=ON needs clang (CMAKE_CXX_COMPILER=clang++); the compiler is ${CMAKE_CXX_COMPILER_ID}")
  endif()
  if(TESSERA_SANITIZE)
    message(FATAL_ERROR "TESSERA_FUZZ=ON sets its own sanitizers; leave TESSERA_SANITIZE empty (it is '${TESSERA_SANITIZE}')")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(spdlog REQUIRED CONFIG)

if(TESSERA_BUILD_TESTS)
  find_package(Catch2 2 REQUIRED CONFIG)
  include(Catch)
  enable_testing()
endif()

add_subdirectory(runtime)
if(NOT TESSERA_ONLY_RUNTIME)
  find_package(MPI REQUIRED COMPONENTS CXX)
  find_package(embree 3 REQUIRED)
  find_package(OpenImageIO REQUIRED CONFIG)
  find_package(CLI11 REQUIRED CONFIG)
  find_package(tomlplusplus REQUIRED CONFIG)
  find_package(nlohmann_json 3 REQUIRED CONFIG)
  # Debian's OIIO target lists /usr/include/opencv4, which exists only with libopencv-core-dev.
  get_target_property(_oiio_inc OpenImageIO::OpenImageIO INTERFACE_INCLUDE_DIRECTORIES)
  if(_oiio_inc)
    list(FILTER _oiio_inc EXCLUDE REGEX "opencv4")
    set_target_properties(OpenImageIO::OpenImageIO PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_oiio_inc}")
  endif()
  add_subdirectory(render)
  add_subdirectory(composite)
  # Tessera::tessera, what applications link (the in-situ API and everything under it).
  add_library(tessera_lib INTERFACE)
  target_link_libraries(tessera_lib INTERFACE tessera_insitu)
  set_target_properties(tessera_lib PROPERTIES EXPORT_NAME tessera)
  add_subdirectory(cli)
endif()

# The installed library: headers under include/tessera (included as "composite/in_situ.h"), the
# static libraries, and a CMake package: find_package(Tessera) + Tessera::tessera (docs/api.md).
if(NOT TESSERA_ONLY_RUNTIME)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  install(TARGETS tessera_lib tessera_insitu tessera_mpi tessera_composite tessera_render tessera_runtime
                  tessera_warnings
          EXPORT TesseraTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
  foreach(_module runtime render composite)
    install(DIRECTORY ${_module} DESTINATION include/tessera FILES_MATCHING PATTERN "*.h")
  endforeach()
  install(EXPORT TesseraTargets NAMESPACE Tessera:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Tessera)
  file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/TesseraConfig.cmake @ONLY CONTENT [[
# Tessera's CMake package: find_package(Tessera) then target_link_libraries(app PRIVATE Tessera::tessera).
include(CMakeFindDependencyMacro)
find_dependency(Threads)
find_dependency(spdlog CONFIG)
find_dependency(MPI COMPONENTS CXX)
find_dependency(embree 3)
find_dependency(ZLIB)
include("${CMAKE_CURRENT_LIST_DIR}/TesseraTargets.cmake")
]])
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/TesseraConfigVersion.cmake
                                   COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/TesseraConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/TesseraConfigVersion.cmake
          DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Tessera)
endif()

if(TESSERA_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(TESSERA_FUZZ AND NOT TESSERA_BUILD_TESTS AND NOT TESSERA_ONLY_RUNTIME)
  add_subdirectory(tests/fuzz)  # else tests/ adds it
endif()
