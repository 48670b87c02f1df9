#pragma once
// The global description of a regular scalar grid: dimensions, spacing and scalar type. Voxel
// (i, j, k) sits at world position (i*sx, j*sy, k*sz); the volume's world box is
// [0, (nx-1)*sx] x [0, (ny-1)*sy] x [0, (nz-1)*sz].

#include "render/math.h"

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace tessera::render {

enum class ScalarType : std::uint8_t { UInt8, UInt16, Float32 };

// "uint8", "uint16", "float32".
std::string_view to_string(ScalarType type);
// Parses the names above; nullopt for anything else.
std::optional<ScalarType> parse_scalar_type(std::string_view name);
// Bytes per voxel.
std::size_t scalar_size(ScalarType type);

struct VolumeDesc {
    Index3 dims{0, 0, 0};
    Vec3 spacing{1, 1, 1};
    ScalarType type = ScalarType::UInt8;

    // Voxels and bytes, or -1 if the count does not fit in 64 bits (dims from a file or a
    // config can be anything: callers that size memory or files check for it).
    std::int64_t num_voxels() const {
        std::int64_t n = 1;
        for (int a = 0; a < 3; ++a) {
            if (dims[a] < 0 || __builtin_mul_overflow(n, dims[a], &n)) return -1;
        }
        return n;
    }
    std::int64_t size_bytes() const {
        std::int64_t bytes = num_voxels();
        if (bytes < 0 ||
            __builtin_mul_overflow(bytes, static_cast<std::int64_t>(scalar_size(type)), &bytes))
            return -1;
        return bytes;
    }
    // World position of the last voxel: the upper corner of the volume's box.
    Vec3 world_extent() const {
        return {(dims[0] - 1) * spacing.x, (dims[1] - 1) * spacing.y, (dims[2] - 1) * spacing.z};
    }
};

// Throws InputError (naming `source`) unless every dim is >= 2 and every spacing is finite and > 0.
void validate(const VolumeDesc& desc, const std::string& source);

}  // namespace tessera::render
