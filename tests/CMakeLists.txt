# One test executable per module; every case is a ctest test with a timeout.
set(TESSERA_TEST_TIMEOUT 120 CACHE STRING "Default per-test timeout in seconds")
add_subdirectory(runtime)
if(NOT TESSERA_ONLY_RUNTIME)
  add_subdirectory(render)
  add_subdirectory(composite)
  add_subdirectory(cli)
endif()
