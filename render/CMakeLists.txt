add_library(tessera_render STATIC
  block.cpp
  bricked_volume.cpp
  block_layout.cpp
  block_renderer.cpp
  camera.cpp
  detail/voxel_file.cpp
  embree_block_accel.cpp
  hdf5_volume.cpp
  nifti_volume.cpp
  nrrd_volume.cpp
  procedural_volume.cpp
  raw_volume.cpp
  ray_kernel_avx2.cpp
  ray_kernel_avx512.cpp
  ray_kernel_scalar.cpp
  sample_range.cpp
  shading.cpp
  transfer_function.cpp
  volume.cpp
)
target_link_libraries(tessera_render PUBLIC tessera_runtime PRIVATE embree tessera_warnings)
# Volume file readers (docs/formats.md). Debian's NIFTIConfig.cmake names /usr/lib/libznz.so.3.0.0,
# which is not installed there, so nifticlib (libnifti2: NIfTI-1 and -2) is found by hand.
# FindHDF5 try-compiles C (the top-level project enables C); HDF5::HDF5 is made global for the
# tests that write HDF5 files (tests/render, tests/tools), so FindHDF5 runs once.
find_package(ZLIB REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
set_target_properties(HDF5::HDF5 PROPERTIES IMPORTED_GLOBAL TRUE)
find_path(TESSERA_NIFTI_INCLUDE_DIR nifti2_io.h PATH_SUFFIXES nifti REQUIRED)
find_library(TESSERA_NIFTI2_LIBRARY nifti2 REQUIRED)
find_library(TESSERA_ZNZ_LIBRARY znz REQUIRED)
target_include_directories(tessera_render PRIVATE ${TESSERA_NIFTI_INCLUDE_DIR})
# HDF5 by its library paths, not the HDF5::HDF5 target: the installed package would otherwise need
# find_dependency(HDF5 COMPONENTS C), which fails in an application project without C enabled.
target_include_directories(tessera_render PRIVATE ${HDF5_C_INCLUDE_DIRS})
target_compile_definitions(tessera_render PRIVATE ${HDF5_C_DEFINITIONS})
target_link_libraries(tessera_render PRIVATE ${TESSERA_NIFTI2_LIBRARY} ${TESSERA_ZNZ_LIBRARY} ZLIB::ZLIB ${HDF5_C_LIBRARIES})
# No FMA contraction: both kernels must classify every sample bit-identically.
set_source_files_properties(ray_kernel_avx2.cpp ray_kernel_scalar.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# GCC 12's AVX-512 headers trip -Wmaybe-uninitialized on _mm512_undefined_*() (a known false positive).
set_source_files_properties(ray_kernel_avx512.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-Wno-maybe-uninitialized")
