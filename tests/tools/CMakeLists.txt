# tessera_write_volume: copies a raw volume into NRRD, NIfTI or HDF5, for the end-to-end tests
# that render every format of the same data. It writes files with the format libraries directly
# (independently of render/'s readers).
find_package(ZLIB REQUIRED)
add_executable(tessera_write_volume write_volume.cpp)
target_include_directories(tessera_write_volume PRIVATE ${TESSERA_NIFTI_INCLUDE_DIR})
target_link_libraries(tessera_write_volume PRIVATE ZLIB::ZLIB HDF5::HDF5 tessera_warnings)
