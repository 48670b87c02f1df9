# The command-line front end. OpenImageIO is confined to image_output.cpp; CLI11 and toml++ stay in
# cli/. The config reader is a library of its own so that test_cli does not link OpenImageIO.
add_library(tessera_cli_config STATIC config.cpp logging.cpp time_series.cpp transfer_function_file.cpp
  volume_file.cpp)
target_link_libraries(tessera_cli_config
  PUBLIC tessera_composite
  PRIVATE tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json tessera_warnings)

add_executable(tessera main.cpp convert_command.cpp render_command.cpp run_stats.cpp image_output.cpp
  frame_writer.cpp trace_output.cpp)
target_link_libraries(tessera PRIVATE tessera_cli_config tessera_mpi CLI11::CLI11
  nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS} tessera_warnings)

# OpenImageIO behind dlopen(): loaded by the output rank when it first writes an image.
add_library(tessera_image_writer MODULE image_writer_plugin.cpp)
target_link_libraries(tessera_image_writer PRIVATE OpenImageIO::OpenImageIO tessera_warnings)
set_target_properties(tessera_image_writer PROPERTIES PREFIX "lib"
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR} CXX_VISIBILITY_PRESET hidden)
add_dependencies(tessera tessera_image_writer)
add_subdirectory(gray_scott)
install(TARGETS tessera RUNTIME DESTINATION bin)
install(TARGETS tessera_image_writer LIBRARY DESTINATION lib/tessera)
