#pragma once
// An NRRD volume (teem.sourceforge.net/nrrd/format.html): an attached .nrrd file or a detached
// .nhdr header whose "data file" holds the voxels. The header parser is our own (Debian's Teem
// is a 2016 snapshot and nrrdLoad reads the whole array; see docs/formats.md).
//
// Accepted: 3 axes (or 4 whose first has size 1), x fastest; types int8, uint8, int16, uint16,
// int32, uint32, float, double (and their C aliases); encodings raw and gzip; little or big
// endian; spacing from "spacings" or axis-aligned "space directions" (their lengths), else 1.
// uint8, uint16 and float load as themselves, the other types as Float32.
//
// Raw data is read per block with pread() (one read per z-slice of the block). gzip cannot
// seek, so the constructor inflates the stream once into an unlinked temporary file in $TMPDIR
// (or /tmp) and blocks are read from there: memory stays bounded, the disk holds one copy of the
// voxels while the volume lives.

#include <memory>
#include <string>

#include "render/volume_source.h"

namespace tessera::render {

namespace detail {
class VoxelFile;
}

class NrrdVolume : public VolumeSource {
  public:
    // Reads and checks the header of `path` (and inflates gzip data). Throws InputError naming
    // the file (and the header line) for a missing file, a directory, a malformed header, an
    // unsupported type, dimension, encoding or "data file" form (LIST, printf patterns), a
    // non-axis-aligned grid, or data whose size does not match the header.
    explicit NrrdVolume(std::string path);
    ~NrrdVolume() override;
    NrrdVolume(const NrrdVolume&) = delete;
    NrrdVolume& operator=(const NrrdVolume&) = delete;

    const VolumeDesc& desc() const override { return desc_; }
    // Thread-safe. Throws InputError naming the file on a short read.
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override { return path_; }

  private:
    std::string path_;
    VolumeDesc desc_;
    std::unique_ptr<detail::VoxelFile> file_;
};

}  // namespace tessera::render
