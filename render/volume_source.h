#pragma once
// Where blocks come from: a procedural field, a file on disk, or (in-situ) the application.
// A source can produce any block of its volume; each rank asks only for its own blocks.

#include "render/block.h"
#include "render/volume.h"

#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace tessera::render {

class VolumeSource {
  public:
    virtual ~VolumeSource() = default;
    virtual const VolumeDesc& desc() const = 0;
    // Reads (or generates) the voxels of `extent` (ghosts included) with value ranges computed.
    // Thread-safe: render workers and I/O tasks may load different blocks concurrently.
    // Throws InputError naming the file for unreadable or short data.
    virtual BlockData load_block(const BlockExtent& extent) const = 0;
    // The value range load_block(extent) would compute (BlockData::range), if the source knows it
    // without reading the voxels (the bricked format stores it per block); nullopt otherwise.
    virtual std::optional<ValueRange> stored_range(const BlockExtent& extent) const {
        return std::nullopt;
    }
    // The macro-cell ranges load_block(extent) would compute (BlockData::macro_ranges), if the
    // source can read them without the voxels; nullopt otherwise. Throws InputError naming the
    // file on a read error.
    virtual std::optional<std::vector<ValueRange>> stored_macro_ranges(
        const BlockExtent& extent) const {
        return std::nullopt;
    }
    // False if the file says no spacing and desc() has the default 1, 1, 1 (an HDF5 dataset
    // without a "spacing" attribute): a config may then give it.
    virtual bool has_spacing() const { return true; }
    // A short human-readable name for logs ("procedural jet 256x256x256", a file path).
    virtual std::string name() const = 0;
};

// A source that passes every call to another: derive from it to change one aspect of a source
// (its spacing, where its blocks come from) and keep the rest.
class ForwardingSource : public VolumeSource {
  public:
    explicit ForwardingSource(std::shared_ptr<VolumeSource> inner) : inner_(std::move(inner)) {}

    const VolumeDesc& desc() const override { return inner_->desc(); }
    BlockData load_block(const BlockExtent& extent) const override {
        return inner_->load_block(extent);
    }
    std::optional<ValueRange> stored_range(const BlockExtent& extent) const override {
        return inner_->stored_range(extent);
    }
    std::optional<std::vector<ValueRange>> stored_macro_ranges(
        const BlockExtent& extent) const override {
        return inner_->stored_macro_ranges(extent);
    }
    bool has_spacing() const override { return inner_->has_spacing(); }
    std::string name() const override { return inner_->name(); }

  protected:
    const VolumeSource& inner() const { return *inner_; }

  private:
    std::shared_ptr<VolumeSource> inner_;
};

}  // namespace tessera::render
