#pragma once
// Tessera's bricked volume format (.tsb), written by `tessera convert` and read out of core:
// every block of one regular decomposition stored contiguously with its ghost voxels, so that a
// block loads with a single pread, and a header with each block's value range, so that blocks
// that the transfer function makes empty are skipped without reading them.
//
// Layout (all integers and floats little-endian; docs/formats.md has the same table):
//   offset  bytes  field
//   0       8      magic "TESSBRIK"
//   8       4      version (uint32, 1)
//   12      4      scalar type (uint32: 0 uint8, 1 uint16, 2 float32)
//   16      24     dims x, y, z (int64)
//   40      24     spacing x, y, z (float64)
//   64      24     block size x, y, z in cells (int64; render/block_layout.h)
//   88      4      ghost voxels per side (uint32, must equal render::kGhostVoxels)
//   92      4      reserved (0)
//   96      8      number of blocks (int64, the layout's, x fastest then y then z)
//   104     8      byte offset of the first block (int64, a multiple of 4096)
//   112     32*n   block table: offset (int64), bytes (int64), range min, max (float32 each),
//                  8 reserved bytes
//   then the blocks, in id order, each at a 4096-byte aligned offset: the voxels
//   voxel_lo..voxel_hi of its BlockExtent, x fastest, then at once its macro-cell ranges
//   (render/block.h: min, max float32 per 8^3 macro-cell, macro grid x fastest), so that a block
//   loads with one read and no pass over its voxels.

#include "render/block_layout.h"
#include "render/volume_source.h"
#include "runtime/temp_file.h"

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace tessera::render {

class BrickedVolume : public VolumeSource {
  public:
    // Opens and validates `path`: magic, version, type, dims, spacing, block size, ghost width,
    // block table against the layout, and that every block lies inside the file. Throws
    // InputError naming the file and the bad field for any problem (missing file, a directory,
    // not a .tsb file, truncated data).
    explicit BrickedVolume(std::string path);
    ~BrickedVolume() override;
    BrickedVolume(const BrickedVolume&) = delete;
    BrickedVolume& operator=(const BrickedVolume&) = delete;

    const VolumeDesc& desc() const override { return desc_; }
    // The file's block size: decompositions with this block size read each block with one pread
    // and know its range from the header. Other block sizes are read from the overlapping
    // stored blocks (correct, but slower, and without stored ranges).
    Index3 block_size() const { return layout_.block_size(); }
    BlockData load_block(const BlockExtent& extent) const override;
    std::optional<ValueRange> stored_range(const BlockExtent& extent) const override;
    // One pread of the ranges stored after the block's voxels.
    std::optional<std::vector<ValueRange>> stored_macro_ranges(
        const BlockExtent& extent) const override;
    std::string name() const override { return path_; }

  private:
    struct Entry {
        std::int64_t offset = 0;
        std::int64_t bytes = 0;
        ValueRange range;
    };
    bool is_stored_block(const BlockExtent& extent) const;

    std::string path_;
    VolumeDesc desc_;
    BlockLayout layout_;
    std::vector<Entry> entries_;
    int fd_ = -1;
};

// Writes a .tsb file: construct, write_block() every block of the layout (any order, from any
// threads), then commit(). The data goes to "<path>.tmp.<pid>" and commit() renames it to `path`,
// so a crash never leaves a partial file under the final name; destroying an uncommitted writer
// removes the temporary file.
class BrickedWriter {
  public:
    // Throws InputError naming `path` if the temporary file cannot be created.
    BrickedWriter(std::string path, const VolumeDesc& desc, Index3 block_size);
    ~BrickedWriter();
    BrickedWriter(const BrickedWriter&) = delete;
    BrickedWriter& operator=(const BrickedWriter&) = delete;

    const BlockLayout& layout() const { return layout_; }
    // Stores `block` (its extent must be a block of layout(), its ranges computed). Thread-safe.
    void write_block(const BlockData& block);
    // Writes the header and block table, flushes the file to disk and renames it into place.
    // Every block must have been written (checked).
    void commit();

  private:
    std::string path_;
    std::unique_ptr<runtime::TempFile> temp_;  // removed unless committed, or if interrupted
    VolumeDesc desc_;
    BlockLayout layout_;
    std::vector<std::int64_t> offsets_;
    std::mutex mutex_;
    std::vector<ValueRange> ranges_;  // guarded by mutex_
    std::vector<bool> written_;  // guarded by mutex_
};

}  // namespace tessera::render
