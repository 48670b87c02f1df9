add_library(tessera_render STATIC
  block.cpp
  block_layout.cpp
  block_renderer.cpp
  camera.cpp
  embree_block_accel.cpp
  procedural_volume.cpp
  raw_volume.cpp
  ray_kernel_avx2.cpp
  ray_kernel_avx512.cpp
  ray_kernel_scalar.cpp
  sample_range.cpp
  transfer_function.cpp
  volume.cpp
)
target_link_libraries(tessera_render PUBLIC tessera_runtime PRIVATE embree tessera_warnings)
# No FMA contraction: both kernels must classify every sample bit-identically.
set_source_files_properties(ray_kernel_avx2.cpp ray_kernel_scalar.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# GCC 12's AVX-512 headers trip -Wmaybe-uninitialized on _mm512_undefined_*() (a known false positive).
set_source_files_properties(ray_kernel_avx512.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-Wno-maybe-uninitialized")
