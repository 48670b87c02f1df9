add_executable(test_render
  block_layout_test.cpp
  block_test.cpp
  block_renderer_test.cpp
  bricked_volume_test.cpp
  camera_test.cpp
  half_test.cpp
  procedural_volume_test.cpp
  raw_volume_test.cpp
  sample_range_test.cpp
  shading_test.cpp
  transfer_function_test.cpp
  volume_formats_test.cpp
)
target_link_libraries(test_render PRIVATE tessera_render Catch2::Catch2WithMain tessera_warnings)
# volume_formats_test writes its gzip, NIfTI (nifti1.h/nifti2.h structs) and HDF5 files itself.
find_package(ZLIB REQUIRED)
target_include_directories(test_render PRIVATE ${TESSERA_NIFTI_INCLUDE_DIR})
target_link_libraries(test_render PRIVATE ZLIB::ZLIB HDF5::HDF5)
catch_discover_tests(test_render PROPERTIES TIMEOUT 120)
