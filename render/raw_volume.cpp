#include "render/raw_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/input_error.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <regex>

namespace tessera::render {

std::optional<RawName> parse_raw_name(const std::string& path) {
    static const std::regex pattern(R"((\d+)x(\d+)x(\d+)_(uint8|uint16|float32)\.raw$)");
    std::smatch match;
    if (!std::regex_search(path, match, pattern)) return std::nullopt;
    RawName name;
    for (int a = 0; a < 3; ++a) {
        // Digits only (the pattern), but maybe more than an int64 holds.
        const std::string digits = match[a + 1].str();
        errno = 0;
        char* end = nullptr;
        const long long v = std::strtoll(digits.c_str(), &end, 10);
        if (errno == ERANGE || v > (std::int64_t(1) << 40)) {
            throw InputError(fmt::format(
                "{}: the name says dims {} x {} x {}; expected at most 2^40 voxels per axis", path,
                match[1].str(), match[2].str(), match[3].str()));
        }
        name.dims[a] = v;
    }
    name.type = *parse_scalar_type(match[4].str());
    return name;
}

namespace {

detail::FileScalar file_scalar(ScalarType type) {
    switch (type) {
        case ScalarType::UInt8:
            return detail::FileScalar::UInt8;
        case ScalarType::UInt16:
            return detail::FileScalar::UInt16;
        case ScalarType::Float32:
            return detail::FileScalar::Float32;
    }
    return detail::FileScalar::UInt8;
}

// Validates `desc` (naming `path`) before the file is looked at.
const VolumeDesc& validated(const VolumeDesc& desc, const std::string& path) {
    validate(desc, path);
    return desc;
}

}  // namespace

RawVolume::RawVolume(std::string path, VolumeDesc desc, std::int64_t header_bytes, bool big_endian)
    : path_(std::move(path)),
      desc_(validated(desc, path_)),
      file_(detail::open_for_reading(path_), path_,
            detail::VoxelLayout{desc_.dims, file_scalar(desc_.type), big_endian, header_bytes,
                                std::nullopt},
            "header bytes") {}

BlockData RawVolume::load_block(const BlockExtent& extent) const {
    return file_.load_block(extent);
}

RawWriter::RawWriter(std::string path, const VolumeDesc& desc)
    : path_(std::move(path)), desc_(desc) {
    const std::int64_t bytes = desc.size_bytes();
    if (bytes < 0) {
        throw InputError(fmt::format("{}: dims {} x {} x {} of {} do not fit in 64-bit bytes",
                                     path_, desc.dims[0], desc.dims[1], desc.dims[2],
                                     to_string(desc.type)));
    }
    temp_ = detail::create_temp_file(path_);
    // A temp_ that cannot be sized is removed by its destructor (this constructor throws).
    if (::ftruncate(temp_->fd(), static_cast<off_t>(bytes)) != 0) {
        throw InputError(fmt::format("{}: cannot size {} to {} bytes: {}", path_, temp_->path(),
                                     bytes, std::strerror(errno)));
    }
}

RawWriter::~RawWriter() = default;

void RawWriter::write_block(const BlockData& b) {
    const auto vb = static_cast<std::int64_t>(scalar_size(desc_.type));
    const Index3 d = b.extent.voxel_dims();
    const std::int64_t row = d[0] * vb;
    for (std::int64_t k = 0; k < d[2]; ++k) {
        for (std::int64_t j = 0; j < d[1]; ++j) {
            const std::int64_t voxel =
                b.extent.voxel_lo[0] + desc_.dims[0] * (b.extent.voxel_lo[1] + j +
                                                        desc_.dims[1] * (b.extent.voxel_lo[2] + k));
            detail::write_exact(temp_->fd(), b.data + (j + d[1] * k) * row, row, voxel * vb,
                                temp_->path());
        }
    }
}

void RawWriter::commit() { detail::commit_temp_file(*temp_, path_); }

}  // namespace tessera::render
