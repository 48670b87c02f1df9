add_library(tessera_render STATIC
  block.cpp
  block_layout.cpp
  block_renderer.cpp
  camera.cpp
  embree_block_accel.cpp
  procedural_volume.cpp
  raw_volume.cpp
  sample_range.cpp
  transfer_function.cpp
  volume.cpp
)
target_link_libraries(tessera_render PUBLIC tessera_runtime PRIVATE embree tessera_warnings)
