#pragma once
// A raw volume file: voxels x fastest, no header (or a header of `header_bytes` skipped).
// Blocks are read with strided pread() of their sub-extent (one read per z-slice of the block's rows), so a rank
// reads only its own blocks and never the whole file.

#include "render/volume_source.h"

#include <optional>
#include <string>

namespace tessera::render {

// Dims and type parsed from an Open SciVis-style name "name_XxYxZ_type.raw"
// (e.g. "ch2better_301x370x316_uint8.raw"); nullopt if the name does not follow it.
struct RawName {
    Index3 dims;
    ScalarType type;
};
std::optional<RawName> parse_raw_name(const std::string& path);

class RawVolume : public VolumeSource {
public:
    // Opens `path` and checks that its size is header_bytes + dims x type. Throws InputError
    // naming the file for a missing file, a directory, or a size mismatch.
    RawVolume(std::string path, VolumeDesc desc, std::int64_t header_bytes = 0,
              bool big_endian = false);
    ~RawVolume() override;
    RawVolume(const RawVolume&) = delete;
    RawVolume& operator=(const RawVolume&) = delete;

    const VolumeDesc& desc() const override { return desc_; }
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override { return path_; }

private:
    // pread() exactly `size` bytes at `offset`; throws InputError naming the file on a short read.
    void read_exact(std::byte* dst, std::int64_t size, std::int64_t offset, std::int32_t block_id) const;

    std::string path_;
    VolumeDesc desc_;
    std::int64_t header_bytes_;
    bool big_endian_;
    int fd_ = -1;
};

}  // namespace tessera::render
