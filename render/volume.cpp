#include "render/volume.h"

#include "runtime/input_error.h"

#include <fmt/format.h>

namespace tessera::render {

std::string_view to_string(ScalarType type) {
    switch (type) {
        case ScalarType::UInt8:
            return "uint8";
        case ScalarType::UInt16:
            return "uint16";
        case ScalarType::Float32:
            return "float32";
    }
    return "?";
}

std::optional<ScalarType> parse_scalar_type(std::string_view name) {
    if (name == "uint8") return ScalarType::UInt8;
    if (name == "uint16") return ScalarType::UInt16;
    if (name == "float32") return ScalarType::Float32;
    return std::nullopt;
}

std::size_t scalar_size(ScalarType type) {
    switch (type) {
        case ScalarType::UInt8:
            return 1;
        case ScalarType::UInt16:
            return 2;
        case ScalarType::Float32:
            return 4;
    }
    return 0;
}

void validate(const VolumeDesc& desc, const std::string& source) {
    for (int a = 0; a < 3; ++a) {
        if (desc.dims[a] < 2) {
            throw InputError(
                fmt::format("{}: dims = [{}, {}, {}]; expected at least 2 voxels per axis", source,
                            desc.dims[0], desc.dims[1], desc.dims[2]));
        }
        if (!(desc.spacing[a] > 0) || !std::isfinite(desc.spacing[a])) {
            throw InputError(
                fmt::format("{}: spacing = {}; expected finite values > 0", source, desc.spacing));
        }
    }
    if (desc.size_bytes() < 0) {
        throw InputError(fmt::format(
            "{}: dims = [{}, {}, {}] of {} hold more than 2^63 bytes; expected a volume whose "
            "size fits in 64 bits",
            source, desc.dims[0], desc.dims[1], desc.dims[2], to_string(desc.type)));
    }
}

}  // namespace tessera::render
