#pragma once
// Writes frames with OpenImageIO: PNG as 8-bit RGB over the background, EXR as float RGBA
// (premultiplied, no background: alpha says where the volume is). The file is written under a
// temporary name in the same directory and renamed, so a crash never leaves a partial file under
// the final name. OpenImageIO itself lives in a module (image_writer_plugin.cpp) loaded on first
// use, so ranks that never write an image never load its ~260 libraries.

#include <array>
#include <string>
#include <vector>

namespace tessera::cli {

// Throws InputError naming `flag` unless `path` ends in .png or .exr and its directory exists.
void check_output_path(const std::string& path, const std::string& flag);

// `rgba`: width*height premultiplied RGBA floats, top row first. Throws std::runtime_error with
// OIIO's message on failure.
void write_frame(const std::string& path, const std::vector<float>& rgba, int width, int height,
                 std::array<float, 3> background);

// Loads the image writer module now if it is not loaded yet (write_frame does it on first use),
// and encodes a 1x1 image of `path`'s format in memory, so that OpenImageIO's one-time set-up
// for the format (finding and opening its plugin: 0.1-0.2 s here) is done too. Throws
// std::runtime_error naming the paths tried if the module cannot be loaded; an encoding error
// is left for the real write to report. Thread-safe.
void load_image_writer(const std::string& path);

}  // namespace tessera::cli
