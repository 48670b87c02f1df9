# test_runtime: unit and concurrency tests of tessera_runtime (also run under TSan, see the
# TESSERA_SANITIZE option). Every case is its own ctest test with a timeout.
add_executable(test_runtime
  check_test.cpp
  epoch_notifier_test.cpp
  work_stealing_deque_test.cpp
  scheduler_test.cpp
  scheduler_cancel_test.cpp
  scheduler_io_test.cpp
  temp_file_test.cpp
)
target_link_libraries(test_runtime PRIVATE tessera_runtime Catch2::Catch2WithMain tessera_warnings)
catch_discover_tests(test_runtime PROPERTIES TIMEOUT 60)
