#include "cli/image_output.h"

#include "runtime/temp_file.h"

#include "composite/blend.h"
#include "runtime/input_error.h"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <stdexcept>
#include <vector>

namespace tessera::cli {
namespace {

std::string extension_of(const std::string& path) {
    std::string ext = std::filesystem::path(path).extension().string();
    for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return ext;
}

}  // namespace

void check_output_path(const std::string& path, const std::string& flag) {
    const std::string ext = extension_of(path);
    if (ext != ".png" && ext != ".exr") {
        throw InputError(flag + " " + path + ": unsupported image format '" + ext +
                         "'; expected a .png (8-bit RGB) or .exr (float RGBA) file name");
    }
    std::filesystem::path dir = std::filesystem::path(path).parent_path();
    if (!dir.empty() && !std::filesystem::is_directory(dir)) {
        throw InputError(flag + " " + path + ": directory " + dir.string() + " does not exist");
    }
}

namespace {

using WriteImage = int (*)(const char*, const void*, int, int, int, char*, std::size_t);

// Loads the image writer module once (next to the executable in the build tree, or in
// ../lib/tessera when installed).
WriteImage image_writer() {
    static WriteImage writer = [] {
        std::error_code ec;
        const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
        std::vector<std::filesystem::path> candidates;
        if (!ec) {
            candidates.push_back(exe.parent_path() / "libtessera_image_writer.so");
            candidates.push_back(exe.parent_path().parent_path() / "lib" / "tessera" /
                                 "libtessera_image_writer.so");
        }
        std::string tried;
        for (const auto& path : candidates) {
            if (void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL)) {
                if (void* symbol = ::dlsym(handle, "tessera_write_image")) {
                    return reinterpret_cast<WriteImage>(symbol);
                }
            }
            const char* why = ::dlerror();
            tried += "\n  " + path.string() + ": " + (why ? why : "no tessera_write_image");
        }
        throw std::runtime_error("cannot load the image writer module:" + tried);
    }();
    return writer;
}

}  // namespace

void write_frame(const std::string& path, const std::vector<float>& rgba, int width, int height,
                 std::array<float, 3> background) {
    const std::string ext = extension_of(path);
    // The writer picks the format by the name: the temporary name keeps the extension.
    runtime::TempFile temp(path, ext);  // removed unless renamed, or if interrupted
    temp.close();
    char error[1024] = {0};
    int status;
    if (ext == ".png") {
        std::vector<std::uint8_t> rgb(static_cast<size_t>(width) * static_cast<size_t>(height) * 3);
        composite::over_background_rgb8(rgba.data(), static_cast<std::int64_t>(width) * height,
                                        background, rgb.data());
        status =
            image_writer()(temp.path().c_str(), rgb.data(), width, height, 3, error, sizeof(error));
    } else {
        status = image_writer()(temp.path().c_str(), rgba.data(), width, height, 4, error,
                                sizeof(error));
    }
    if (status != 0) throw std::runtime_error("writing " + path + " failed: " + error);
    temp.commit();
}

}  // namespace tessera::cli
