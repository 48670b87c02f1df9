#pragma once
// The embedded default volume: a deterministic turbulent jet. A plume rises along +z from a
// nozzle near the bottom face, widens and breaks up with height (fractal value noise displaces and
// modulates it). The air around it is exactly 0 (empty blocks), the plume's fringe holds low,
// transparent values and its core high, opaque ones. Every voxel is a pure function of its global
// index and the dims, so any decomposition generates identical voxels, and each rank generates
// only its own blocks.

#include "render/volume_source.h"

namespace tessera::render {

class ProceduralVolume : public VolumeSource {
  public:
    // Throws InputError if desc is invalid (see validate()).
    explicit ProceduralVolume(VolumeDesc desc);

    const VolumeDesc& desc() const override { return desc_; }
    BlockData load_block(const BlockExtent& extent) const override;
    std::string name() const override;

    // The field at normalized position (u, v, w) in [0, 1]^3, in [0, 1].
    static float field(double u, double v, double w);

  private:
    VolumeDesc desc_;
};

}  // namespace tessera::render
