# Micro-benchmarks (TESSERA_BUILD_BENCHMARKS=ON, Release). Each prints CSV rows with its baseline
# measured in the same run, the commit and the machine; none is run by ctest.
add_executable(bench_block_renderer render/block_renderer_bench.cpp)
target_link_libraries(bench_block_renderer PRIVATE tessera_render tessera_warnings)
add_executable(bench_blend composite/blend_bench.cpp)
target_link_libraries(bench_blend PRIVATE tessera_composite tessera_warnings)
# The task runtime against oneTBB (libtbb-dev: a benchmark-only dependency).
find_package(TBB CONFIG)
if(TBB_FOUND)
  add_executable(bench_scheduler runtime/scheduler_bench.cpp)
  target_link_libraries(bench_scheduler PRIVATE tessera_runtime TBB::tbb tessera_warnings)
else()
  message(STATUS "oneTBB not found (apt-get install libtbb-dev): bench_scheduler is not built")
endif()
# One rank, every block size of a list in turn per frame: what blocks cost, paired frame by frame.
add_executable(bench_decomposition composite/decomposition_bench.cpp)
target_link_libraries(bench_decomposition PRIVATE tessera_cli_config tessera_warnings)
# Cross-rank load balancing over many simulated ranks, time-free (estimated costs).
add_executable(bench_balance composite/balance_bench.cpp)
target_link_libraries(bench_balance PRIVATE tessera_cli_config tessera_warnings)
