#include "cli/image_output.h"

#include "runtime/temp_file.h"

#include "composite/blend.h"
#include "runtime/input_error.h"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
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
using EncodeImage = int (*)(const char*, const void*, int, int, int, unsigned char**, std::size_t*,
                            char*, std::size_t);

struct ImageWriter {
    WriteImage write = nullptr;
    EncodeImage encode = nullptr;  // absent in an older module: then write by name
};

// Loads the image writer module once (next to the executable in the build tree, or in
// ../lib/tessera when installed).
const ImageWriter& image_writer() {
    static const ImageWriter writer = [] {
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
                    ImageWriter w;
                    w.write = reinterpret_cast<WriteImage>(symbol);
                    w.encode =
                        reinterpret_cast<EncodeImage>(::dlsym(handle, "tessera_encode_image"));
                    return w;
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

void load_image_writer(const std::string& path) {
    const ImageWriter& writer = image_writer();
    if (!writer.encode) return;
    const bool png = extension_of(path) == ".png";
    const std::uint8_t rgb[3] = {0, 0, 0};
    const float rgba[4] = {0, 0, 0, 0};
    unsigned char* bytes = nullptr;
    std::size_t size = 0;
    char error[256] = {0};
    if (writer.encode(path.c_str(), png ? static_cast<const void*>(rgb) : rgba, 1, 1, png ? 3 : 4,
                      &bytes, &size, error, sizeof(error)) == 0) {
        std::free(bytes);
    }
}

void write_frame(const std::string& path, const std::vector<float>& rgba, int width, int height,
                 std::array<float, 3> background) {
    const std::string ext = extension_of(path);
    std::vector<std::uint8_t> rgb;
    const void* pixels = rgba.data();
    int channels = 4;
    if (ext == ".png") {
        rgb.resize(static_cast<size_t>(width) * static_cast<size_t>(height) * 3);
        composite::over_background_rgb8(rgba.data(), static_cast<std::int64_t>(width) * height,
                                        background, rgb.data());
        pixels = rgb.data();
        channels = 3;
    }
    const ImageWriter& writer = image_writer();
    char error[1024] = {0};
    if (writer.encode) {
        // Encoded in memory, then written to a file without a name until it is complete: even a
        // SIGKILL mid-write leaves nothing behind (runtime/temp_file.h).
        unsigned char* bytes = nullptr;
        std::size_t size = 0;
        const int status = writer.encode(path.c_str(), pixels, width, height, channels, &bytes,
                                         &size, error, sizeof(error));
        if (status == 1) throw std::runtime_error("writing " + path + " failed: " + error);
        if (status == 0) {
            const std::unique_ptr<unsigned char, void (*)(void*)> owned(bytes, std::free);
            runtime::TempFile temp(path);
            temp.write_all(bytes, size);
            temp.commit();
            return;
        }
    }
    // The writer picks the format by the name: the temporary name keeps the extension.
    runtime::TempFile temp(path, ext, runtime::TempFile::Naming::Named);  // it reopens the file
    temp.close();
    if (writer.write(temp.path().c_str(), pixels, width, height, channels, error, sizeof(error)) !=
        0) {
        throw std::runtime_error("writing " + path + " failed: " + error);
    }
    temp.commit();
}

}  // namespace tessera::cli
