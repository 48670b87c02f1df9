#pragma once
// Per-tile visibility and front-to-back order of blocks.
//
// Order: blocks are sorted by their Manhattan distance, in block-grid coordinates, from the
// camera's block (per axis, the number of block slabs between the camera and the block; 0 when the
// camera is within that slab), ties broken by block id. If block A can occlude block B then A is
// no farther on any axis and strictly nearer on one, so this is a valid front-to-back order for
// perspective views, with the camera outside or inside the volume; blocks with equal distance
// never overlap along a ray.

#include "render/block_layout.h"
#include "render/camera.h"
#include "render/math.h"

#include <cstdint>
#include <vector>

namespace tessera::composite {

// Tiles of `tile_w` x `tile_h` pixels covering the image row by row (edge tiles smaller).
std::vector<render::Rect> make_tiles(int width, int height, int tile_w, int tile_h);

// The camera's block-grid coordinate per axis, clamped to [-1, grid].
render::Index3 camera_block(const render::BlockLayout& layout, render::Vec3 eye);

// Manhattan distance of block `id` from the camera block `camera`.
std::int64_t manhattan_distance(const render::BlockLayout& layout, render::Index3 camera,
                                std::int32_t id);

// For every tile, the blocks in `candidates` whose footprint meets the tile, front to back.
// `footprints[id]` is the block's pixel footprint (only read for candidates).
std::vector<std::vector<std::int32_t>> visibility_orders(
    const render::BlockLayout& layout, const std::vector<render::Rect>& footprints,
    const std::vector<std::int32_t>& candidates, const std::vector<render::Rect>& tiles, int tile_w,
    int tile_h, render::Vec3 eye);

}  // namespace tessera::composite
