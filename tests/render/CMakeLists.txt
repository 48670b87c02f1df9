add_executable(test_render
  block_layout_test.cpp
  block_renderer_test.cpp
  camera_test.cpp
  procedural_volume_test.cpp
  raw_volume_test.cpp
  sample_range_test.cpp
  transfer_function_test.cpp
)
target_link_libraries(test_render PRIVATE tessera_render Catch2::Catch2WithMain tessera_warnings)
catch_discover_tests(test_render PROPERTIES TIMEOUT 120)
