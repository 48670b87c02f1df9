// The OpenImageIO image writer, built as a module that the tessera executable loads with
// dlopen() on the output rank only, the first time it writes an image: OpenImageIO pulls in
// ~260 shared libraries (0.7 s and tens of MB per process), which the other ranks of a job — and
// runs without -o — never need.

#include <OpenImageIO/imageio.h>

#include <cstdio>
#include <cstring>
#include <string>

namespace {

void set_error(char* error, std::size_t size, const std::string& text) {
    if (size == 0) return;
    std::snprintf(error, size, "%s", text.c_str());
}

}  // namespace

// Writes `pixels` (width x height x channels, top row first; uint8 when channels == 3, float when
// channels == 4) to `path`, whose extension selects the format. Returns 0 on success, else 1 with
// a message in `error`.
extern "C" __attribute__((visibility("default"))) int tessera_write_image(const char* path,
                                                                          const void* pixels,
                                                                          int width, int height,
                                                                          int channels, char* error,
                                                                          std::size_t error_size) {
    auto out = OIIO::ImageOutput::create(path);
    if (!out) {
        set_error(error, error_size,
                  std::string("cannot create an image writer: ") + OIIO::geterror());
        return 1;
    }
    const OIIO::TypeDesc type = channels == 3 ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::FLOAT;
    OIIO::ImageSpec spec(width, height, channels, type);
    if (channels == 4) spec.alpha_channel = 3;
    bool ok = out->open(path, spec) && out->write_image(type, pixels);
    ok = out->close() && ok;
    if (!ok) {
        set_error(error, error_size, out->geterror());
        return 1;
    }
    return 0;
}
