#pragma once
// A 3D dataset of an HDF5 file (Debian's serial libhdf5), e.g. "/volume" or "/group/density".
//
// HDF5 stores arrays in C order, last index fastest, so a dataset of shape [nz][ny][nx] is a
// volume of dims (nx, ny, nz): the LAST dimension is x. Integer datasets of 8, 16 or 32 bits and
// float datasets of 32 or 64 bits, any byte order, chunked or compressed as HDF5 allows. uint8,
// uint16 and float32 load as themselves, the others as Float32 (HDF5 converts them on read).
// Spacing comes from an optional attribute "spacing" on the dataset (3 numbers, x y z order),
// else (1, 1, 1).
//
// Each block is one hyperslab read (H5Sselect_hyperslab + H5Dread) straight into the block's
// storage. Debian's HDF5 is built without thread-safety, so every HDF5 call made by any
// Hdf5Volume goes through one process-wide mutex: blocks of HDF5 volumes load one at a time.

#include <cstdint>
#include <string>

#include "render/volume_source.h"

namespace tessera::render {

class Hdf5Volume : public VolumeSource {
  public:
    // Opens `path` read-only and checks `dataset`. Throws InputError naming the file and the
    // dataset for a missing file, a directory, a file HDF5 cannot open (not HDF5, truncated), a
    // missing dataset or a group, a dataset that is not 3D, an unsupported type (64-bit
    // integers, float16, compound, string, ...), or a bad "spacing" attribute.
    Hdf5Volume(std::string path, std::string dataset);
    ~Hdf5Volume() override;
    Hdf5Volume(const Hdf5Volume&) = delete;
    Hdf5Volume& operator=(const Hdf5Volume&) = delete;

    const VolumeDesc& desc() const override { return desc_; }
    bool has_spacing() const override { return has_spacing_; }
    // Thread-safe (serialized with every other HDF5 call, see above). Throws InputError naming
    // the file, the dataset and the block when HDF5 cannot read it.
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override { return path_; }
    const std::string& dataset() const { return dataset_; }

  private:
    std::string path_;
    std::string dataset_;
    VolumeDesc desc_;
    bool has_spacing_ = false;  // the dataset has a "spacing" attribute
    // hid_t values (int64_t in HDF5 1.10 and later), kept as plain integers so that this header
    // does not include hdf5.h.
    std::int64_t file_ = -1;
    std::int64_t dataset_id_ = -1;
};

}  // namespace tessera::render
