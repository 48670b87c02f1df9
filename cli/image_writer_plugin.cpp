// The OpenImageIO image writer, built as a module that the tessera executable loads with
// dlopen() on the output rank only, the first time it writes an image: OpenImageIO pulls in
// ~260 shared libraries (0.7 s and tens of MB per process), which the other ranks of a job — and
// runs without -o — never need.

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

namespace {

void set_error(char* error, std::size_t size, const std::string& text) {
    if (size == 0) return;
    std::snprintf(error, size, "%s", text.c_str());
}

// A writer for the format of `name`'s extension, or null with a message in `error`.
std::unique_ptr<OIIO::ImageOutput> create_writer(const char* name, char* error, std::size_t size) {
    auto out = OIIO::ImageOutput::create(name);
    if (!out) {
        set_error(error, size, std::string("cannot create an image writer: ") + OIIO::geterror());
    }
    return out;
}

// Opens, writes and closes `out` for `pixels` (see tessera_write_image); false with a message.
bool write_pixels(OIIO::ImageOutput& out, const char* name, const void* pixels, int width,
                  int height, int channels, char* error, std::size_t error_size) {
    const OIIO::TypeDesc type = channels == 3 ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::FLOAT;
    OIIO::ImageSpec spec(width, height, channels, type);
    if (channels == 4) spec.alpha_channel = 3;
    // PNG: zlib level 1 and every row filtered "up" (libpng's PNG_FILTER_UP). A 1920x1080 frame
    // of configs/default.toml then encodes in 22 ms and 195 KB here, against 92 ms and 143 KB
    // with OIIO's defaults (level 6, libpng trying every filter on every row): an orbit's
    // output rank encodes while it renders, and the encoding took a core for most of a frame.
    spec.attribute("png:compressionLevel", 1);
    spec.attribute("png:filter", 32);
    bool ok = out.open(name, spec) && out.write_image(type, pixels);
    ok = out.close() && ok;
    if (!ok) set_error(error, error_size, out.geterror());
    return ok;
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
    auto out = create_writer(path, error, error_size);
    if (!out) return 1;
    return write_pixels(*out, path, pixels, width, height, channels, error, error_size) ? 0 : 1;
}

// Encodes `pixels` (as tessera_write_image takes them) in the format of `name`'s extension into
// memory, so that the caller can write the bytes to a file without a name (O_TMPFILE): sets
// *data (malloc'd: the caller frees it) and *size and returns 0; returns 2 if this format's
// writer cannot write to memory (the caller then writes by name), else 1 with a message.
extern "C" __attribute__((visibility("default"))) int tessera_encode_image(
    const char* name, const void* pixels, int width, int height, int channels, unsigned char** data,
    std::size_t* size, char* error, std::size_t error_size) {
    std::vector<unsigned char> bytes;
    OIIO::Filesystem::IOVecOutput memory(bytes);  // declared first: it outlives the writer
    auto out = create_writer(name, error, error_size);
    if (!out) return 1;
    if (!out->supports("ioproxy") || !out->set_ioproxy(&memory)) return 2;
    if (!write_pixels(*out, name, pixels, width, height, channels, error, error_size)) return 1;
    *data = static_cast<unsigned char*>(std::malloc(bytes.empty() ? 1 : bytes.size()));
    if (!*data) {
        set_error(error, error_size, "out of memory for the encoded image");
        return 1;
    }
    std::memcpy(*data, bytes.data(), bytes.size());
    *size = bytes.size();
    return 0;
}
