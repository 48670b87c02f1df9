#include "cli/image_output.h"

#include "composite/blend.h"
#include "runtime/input_error.h"

#include <OpenImageIO/imageio.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <stdexcept>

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

void write_frame(const std::string& path, const std::vector<float>& rgba, int width, int height,
                 std::array<float, 3> background) {
    const std::string ext = extension_of(path);
    const std::filesystem::path final_path(path);
    const std::string temp = (final_path.parent_path() /
                              (final_path.stem().string() + ".tmp" + std::to_string(::getpid()) + ext))
                                 .string();
    auto out = OIIO::ImageOutput::create(temp);
    if (!out) throw std::runtime_error("cannot create an image writer for " + path + ": " + OIIO::geterror());
    bool ok;
    if (ext == ".png") {
        std::vector<std::uint8_t> rgb(static_cast<size_t>(width) * static_cast<size_t>(height) * 3);
        composite::over_background_rgb8(rgba.data(), static_cast<std::int64_t>(width) * height,
                                        background, rgb.data());
        OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
        ok = out->open(temp, spec) && out->write_image(OIIO::TypeDesc::UINT8, rgb.data());
    } else {
        OIIO::ImageSpec spec(width, height, 4, OIIO::TypeDesc::FLOAT);
        spec.alpha_channel = 3;
        ok = out->open(temp, spec) && out->write_image(OIIO::TypeDesc::FLOAT, rgba.data());
    }
    ok = out->close() && ok;
    if (!ok) {
        std::string error = out->geterror();
        std::remove(temp.c_str());
        throw std::runtime_error("writing " + path + " failed: " + error);
    }
    std::error_code ec;
    std::filesystem::rename(temp, final_path, ec);
    if (ec) {
        std::remove(temp.c_str());
        throw std::runtime_error("renaming " + temp + " to " + path + " failed: " + ec.message());
    }
}

}  // namespace tessera::cli
