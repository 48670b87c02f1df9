# One test executable per module; every case is a ctest test with a timeout.
set(TESSERA_TEST_TIMEOUT 120 CACHE STRING "Default per-test timeout in seconds")
add_subdirectory(runtime)
if(NOT TESSERA_ONLY_RUNTIME)
  add_subdirectory(render)
  add_subdirectory(composite)
  add_subdirectory(cli)
  add_subdirectory(tools)
endif()

if(TESSERA_BUILD_BENCHMARKS AND NOT TESSERA_ONLY_RUNTIME)
  execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                  OUTPUT_VARIABLE _commit OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  add_compile_definitions(TESSERA_COMMIT="${_commit}")
  add_subdirectory(bench)
endif()
