# Micro-benchmarks (TESSERA_BUILD_BENCHMARKS=ON, Release). Each prints CSV rows with its baseline
# measured in the same run, the commit and the machine; none is run by ctest.
add_executable(bench_block_renderer render/block_renderer_bench.cpp)
target_link_libraries(bench_block_renderer PRIVATE tessera_render tessera_warnings)
add_executable(bench_blend composite/blend_bench.cpp)
target_link_libraries(bench_blend PRIVATE tessera_composite tessera_warnings)
