add_executable(test_composite
  balance_feedback_test.cpp
  block_cache_test.cpp
  blend_test.cpp
  bsp_renderer_test.cpp
  distribution_test.cpp
  frame_renderer_test.cpp
  local_cluster.cpp
  message_test.cpp
  node_blocks_test.cpp
  offline_frame_test.cpp
  output_frame_test.cpp
  plan_test.cpp
  tile_stealing_test.cpp
  visibility_test.cpp
  work_assignment_test.cpp
)
target_link_libraries(test_composite PRIVATE tessera_composite Catch2::Catch2WithMain tessera_warnings)
target_compile_definitions(test_composite PRIVATE
  TESSERA_BRAIN_RAW="${PROJECT_SOURCE_DIR}/data/ch2better_301x370x316_uint8.raw")
# The seam tests render many frames of the brain: under the sanitizers (-O1, ASan + UBSan) on a
# slow 2-core host one took more than 300 s (CI on a 2.0 GHz Xeon), so they get three times as
# long there.
if(TESSERA_SANITIZE)
  set(_composite_timeout 900)
else()
  set(_composite_timeout 300)
endif()
catch_discover_tests(test_composite PROPERTIES TIMEOUT ${_composite_timeout})

# The in-situ API under mpirun (its own main initializes MPI).
add_executable(test_in_situ in_situ_test.cpp mpi_catch_main.cpp)
target_link_libraries(test_in_situ PRIVATE tessera_insitu MPI::MPI_CXX Catch2::Catch2 tessera_warnings)
foreach(_np 1 2 3)
  add_test(NAME mpi.in_situ_api_np${_np}
    COMMAND bash -c "source ${PROJECT_SOURCE_DIR}/scripts/env.sh && mpirun -np ${_np} $<TARGET_FILE:test_in_situ>")
  set_tests_properties(mpi.in_situ_api_np${_np} PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
endforeach()

# The MPI transport itself under mpirun: statistics and trace as a caller reads them.
add_executable(test_mpi_transport mpi_transport_test.cpp mpi_catch_main.cpp)
target_link_libraries(test_mpi_transport PRIVATE tessera_mpi MPI::MPI_CXX Catch2::Catch2 tessera_warnings)
foreach(_np 2 3)
  add_test(NAME mpi.transport_np${_np}
    COMMAND bash -c "source ${PROJECT_SOURCE_DIR}/scripts/env.sh && mpirun -np ${_np} $<TARGET_FILE:test_mpi_transport> '~[large]'")
  set_tests_properties(mpi.transport_np${_np} PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
endforeach()
# Messages and gathers past MPI's int counts (2 GiB): about 8 GiB of memory, so apart, at np 2.
# Skipped (exit 77) on a machine with less than 12 GiB available.
add_test(NAME mpi.transport_large
  COMMAND bash -c "avail=$(awk '/MemAvailable/ {print $2}' /proc/meminfo); if [ \"\${avail:-0}\" -lt 12582912 ]; then echo \"mpi.transport_large: $avail KiB available, needs 12 GiB: skipped\"; exit 77; fi; source ${PROJECT_SOURCE_DIR}/scripts/env.sh && mpirun -np 2 $<TARGET_FILE:test_mpi_transport> '[large]'")
set_tests_properties(mpi.transport_large PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE LABELS large
  SKIP_RETURN_CODE 77)
