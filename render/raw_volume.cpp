#include "render/raw_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/input_error.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <regex>

namespace tessera::render {

std::optional<RawName> parse_raw_name(const std::string& path) {
    static const std::regex pattern(R"((\d+)x(\d+)x(\d+)_(uint8|uint16|float32)\.raw$)");
    std::smatch match;
    if (!std::regex_search(path, match, pattern)) return std::nullopt;
    RawName name;
    for (int a = 0; a < 3; ++a) name.dims[a] = std::stoll(match[a + 1].str());
    name.type = *parse_scalar_type(match[4].str());
    return name;
}

RawVolume::RawVolume(std::string path, VolumeDesc desc, std::int64_t header_bytes, bool big_endian)
    : path_(std::move(path)), desc_(desc), header_bytes_(header_bytes), big_endian_(big_endian) {
    validate(desc_, path_);
    struct stat info {};
    if (::stat(path_.c_str(), &info) != 0) {
        throw InputError(
            fmt::format("{}: cannot open volume file: {}", path_, std::strerror(errno)));
    }
    if (S_ISDIR(info.st_mode)) {
        throw InputError(fmt::format("{}: is a directory; expected a volume file", path_));
    }
    std::int64_t expected = header_bytes_ + desc_.size_bytes();
    if (static_cast<std::int64_t>(info.st_size) != expected) {
        throw InputError(fmt::format(
            "{}: file size is {} bytes; expected {} = {}x{}x{} voxels x {} bytes ({}){}", path_,
            static_cast<std::int64_t>(info.st_size), expected, desc_.dims[0], desc_.dims[1],
            desc_.dims[2], scalar_size(desc_.type), to_string(desc_.type),
            header_bytes_ ? fmt::format(" + {} header bytes", header_bytes_) : std::string()));
    }
    fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) {
        throw InputError(
            fmt::format("{}: cannot open volume file: {}", path_, std::strerror(errno)));
    }
}

RawVolume::~RawVolume() {
    if (fd_ >= 0) ::close(fd_);
}

BlockData RawVolume::load_block(const BlockExtent& extent) const {
    BlockData block = allocate_block(extent, desc_.type);
    const auto voxel_bytes = static_cast<std::int64_t>(scalar_size(desc_.type));
    Index3 d = extent.voxel_dims();
    const std::int64_t row_bytes = d[0] * voxel_bytes;
    std::byte* out = block.storage->data();
    // One pread per z-slice: the rows voxel_lo[1]..voxel_hi[1] are contiguous in the file when
    // read at full width, which costs a few times more bytes than the block's own rows but far
    // fewer system calls (the page cache makes bytes cheap, syscalls are not).
    const std::int64_t file_row_bytes = desc_.dims[0] * voxel_bytes;
    std::vector<std::byte> slice(static_cast<size_t>(d[1] * file_row_bytes));
    for (std::int64_t k = 0; k < d[2]; ++k) {
        std::int64_t voxel =
            desc_.dims[0] * (extent.voxel_lo[1] + desc_.dims[1] * (extent.voxel_lo[2] + k));
        detail::read_exact(fd_, slice.data(), static_cast<std::int64_t>(slice.size()),
                           header_bytes_ + voxel * voxel_bytes,
                           fmt::format("{} (block {})", path_, extent.id));
        for (std::int64_t j = 0; j < d[1]; ++j) {
            std::memcpy(out + (j + d[1] * k) * row_bytes,
                        slice.data() + j * file_row_bytes + extent.voxel_lo[0] * voxel_bytes,
                        static_cast<size_t>(row_bytes));
        }
    }
    if (big_endian_ && voxel_bytes > 1) {
        for (std::size_t i = 0; i + static_cast<size_t>(voxel_bytes) <= block.storage->size();
             i += static_cast<size_t>(voxel_bytes)) {
            std::reverse(out + i, out + i + voxel_bytes);
        }
    }
    compute_value_ranges(block);
    return block;
}

RawWriter::RawWriter(std::string path, const VolumeDesc& desc)
    : path_(std::move(path)), temp_(fmt::format("{}.tmp.{}", path_, ::getpid())), desc_(desc) {
    fd_ = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0)
        throw InputError(
            fmt::format("{}: cannot create {}: {}", path_, temp_, std::strerror(errno)));
    if (::ftruncate(fd_, static_cast<off_t>(desc.size_bytes())) != 0) {
        throw InputError(fmt::format("{}: cannot size {} to {} bytes: {}", path_, temp_,
                                     desc.size_bytes(), std::strerror(errno)));
    }
}

RawWriter::~RawWriter() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(temp_.c_str());
}

void RawWriter::write_block(const BlockData& b) {
    const auto vb = static_cast<std::int64_t>(scalar_size(desc_.type));
    const Index3 d = b.extent.voxel_dims();
    const std::int64_t row = d[0] * vb;
    for (std::int64_t k = 0; k < d[2]; ++k) {
        for (std::int64_t j = 0; j < d[1]; ++j) {
            const std::int64_t voxel =
                b.extent.voxel_lo[0] + desc_.dims[0] * (b.extent.voxel_lo[1] + j +
                                                        desc_.dims[1] * (b.extent.voxel_lo[2] + k));
            detail::write_exact(fd_, b.data + (j + d[1] * k) * row, row, voxel * vb, temp_);
        }
    }
}

void RawWriter::commit() {
    if (::fsync(fd_) != 0)
        throw InputError(fmt::format("{}: fsync failed: {}", temp_, std::strerror(errno)));
    ::close(fd_);
    fd_ = -1;
    if (std::rename(temp_.c_str(), path_.c_str()) != 0) {
        throw InputError(
            fmt::format("{}: cannot rename {} into place: {}", path_, temp_, std::strerror(errno)));
    }
    committed_ = true;
}

}  // namespace tessera::render
