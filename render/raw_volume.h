#pragma once
// A raw volume file: voxels x fastest, no header (or a header of `header_bytes` skipped).
// Blocks are read with strided pread() of their sub-extent (one read per z-slice of the block's
// rows), so a rank reads only its own blocks and never the whole file.

#include "render/detail/voxel_file.h"
#include "render/volume_source.h"
#include "runtime/temp_file.h"

#include <memory>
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

    const VolumeDesc& desc() const override { return desc_; }
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override { return path_; }

  private:
    std::string path_;
    VolumeDesc desc_;
    detail::VoxelFile file_;
};

// Writes a raw copy (x fastest, little-endian, no header): construct, write_block() every block
// of a layout (any order, from any threads: rows go where they lie, ghost rows twice with equal
// values), then commit(). Written under an unpredictable temporary name (runtime/temp_file.h)
// and renamed by commit(), so a crash never leaves a partial file under the final name; an
// uncommitted writer removes it.
class RawWriter {
  public:
    // Throws InputError naming `path` if the temporary file cannot be created or sized.
    RawWriter(std::string path, const VolumeDesc& desc);
    ~RawWriter();
    RawWriter(const RawWriter&) = delete;
    RawWriter& operator=(const RawWriter&) = delete;
    void write_block(const BlockData& block);
    void commit();

  private:
    std::string path_;
    std::unique_ptr<runtime::TempFile> temp_;  // removed unless committed, or if interrupted
    VolumeDesc desc_;
};

}  // namespace tessera::render
