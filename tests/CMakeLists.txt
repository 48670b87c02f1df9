# One test executable per module; every case is a ctest test with a timeout.
set(TESSERA_TEST_TIMEOUT 120 CACHE STRING "Default per-test timeout in seconds")
add_subdirectory(runtime)
if(NOT TESSERA_ONLY_RUNTIME)
  add_subdirectory(render)
  add_subdirectory(composite)
  add_subdirectory(cli)
  add_subdirectory(tools)
  add_subdirectory(fuzz)
endif()

if(TESSERA_BUILD_BENCHMARKS AND NOT TESSERA_ONLY_RUNTIME)
  execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                  OUTPUT_VARIABLE _commit OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  add_compile_definitions(TESSERA_COMMIT="${_commit}")
  add_subdirectory(bench)
endif()

if(NOT TESSERA_ONLY_RUNTIME)
  # The installed package works from an outside project (find_package(Tessera)).
  add_test(NAME package.outside_project_builds_and_runs
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package/outside_project.sh ${PROJECT_BINARY_DIR}
            ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/package_work)
  set_tests_properties(package.outside_project_builds_and_runs PROPERTIES TIMEOUT 400 RUN_SERIAL TRUE)
endif()
