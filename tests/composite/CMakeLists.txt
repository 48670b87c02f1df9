add_executable(test_composite
  blend_test.cpp
  distribution_test.cpp
  frame_renderer_test.cpp
  local_cluster.cpp
  message_test.cpp
  offline_frame_test.cpp
  plan_test.cpp
  visibility_test.cpp
)
target_link_libraries(test_composite PRIVATE tessera_composite Catch2::Catch2WithMain tessera_warnings)
target_compile_definitions(test_composite PRIVATE
  TESSERA_BRAIN_RAW="${PROJECT_SOURCE_DIR}/data/ch2better_301x370x316_uint8.raw")
catch_discover_tests(test_composite PROPERTIES TIMEOUT 300)
