#pragma once
// A NIfTI-1 or NIfTI-2 volume: .nii, .nii.gz (and .hdr/.img pairs). nifticlib (Debian's
// libnifti2) reads and checks the header; the voxels are read per block by us.
//
// Accepted: 3D images (dim[0] = 3, or 4 with dim[4] = 1), x fastest as in Tessera; datatypes
// uint8, int8, uint16, int16, uint32, int32, float32, float64, either byte order. uint8, uint16
// and float32 load as themselves, the others as Float32. When scl_slope is non-zero and
// (scl_slope, scl_inter) != (1, 0) the volume is Float32 of value * scl_slope + scl_inter
// (computed in double). Spacing is |pixdim[1..3]|; qform, sform and units are not used (the
// grid is drawn axis-aligned in index order).
//
// Uncompressed data is read per block with pread() at vox_offset. A .gz file cannot seek, so the
// constructor inflates it once into an unlinked temporary file in $TMPDIR (or /tmp) and blocks
// are read from there (see docs/formats.md).

#include <memory>
#include <string>

#include "render/volume_source.h"

namespace tessera::render {

namespace detail {
class VoxelFile;
}

class NiftiVolume : public VolumeSource {
  public:
    // Reads and checks the header of `path` (and inflates .gz data). Throws InputError naming
    // the file and the bad value for a missing file, a directory, a file nifticlib cannot read,
    // ANALYZE or ASCII files, a datatype other than those above (complex, RGB, 64-bit integers,
    // ...), images that are not 3D (2D, time series, vectors), a zero or non-finite pixdim, or
    // data whose size does not match the header. Thread-safe (header reads are serialized).
    explicit NiftiVolume(std::string path);
    ~NiftiVolume() override;
    NiftiVolume(const NiftiVolume&) = delete;
    NiftiVolume& operator=(const NiftiVolume&) = delete;

    const VolumeDesc& desc() const override { return desc_; }
    // Thread-safe. Throws InputError naming the file on a short read.
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override { return path_; }
    // True when scl_slope / scl_inter apply (the volume is then Float32).
    bool is_scaled() const { return is_scaled_; }

  private:
    std::string path_;
    VolumeDesc desc_;
    bool is_scaled_ = false;
    std::unique_ptr<detail::VoxelFile> file_;
};

}  // namespace tessera::render
