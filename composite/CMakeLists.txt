add_library(tessera_composite STATIC
  blend.cpp
  blend_avx2.cpp
  block_cache.cpp
  block_ranges.cpp
  balance_feedback.cpp
  block_summary.cpp
  bsp_renderer.cpp
  compositor.cpp
  cost_estimate.cpp
  distribution.cpp
  frame_plan.cpp
  frame_renderer.cpp
  frame_renderer_setup.cpp
  in_process_transport.cpp
  node_blocks.cpp
  message.cpp
  opacity_culling.cpp
  output_frame.cpp
  plan.cpp
  visibility.cpp
  work_assignment.cpp
)
target_link_libraries(tessera_composite PUBLIC tessera_render tessera_runtime PRIVATE tessera_warnings)

# The MPI transport is its own library so that unit tests (in-process transport) need no MPI.
add_library(tessera_mpi STATIC mpi_transport.cpp)
target_link_libraries(tessera_mpi PUBLIC tessera_composite MPI::MPI_CXX PRIVATE tessera_warnings)
# The estimator must give bit-identical costs on every rank (cost_estimate.h).
set_source_files_properties(blend.cpp blend_avx2.cpp cost_estimate.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

# The in-situ API (composite/in_situ.h) for applications: renders an application's blocks over
# MPI. Installed with the rest of the library as Tessera::tessera (see the top-level CMakeLists).
add_library(tessera_insitu STATIC in_situ.cpp)
target_link_libraries(tessera_insitu PUBLIC tessera_mpi PRIVATE tessera_warnings)
