#include "composite/visibility.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace tessera::composite {

using render::Index3;
using render::Rect;

std::vector<Rect> make_tiles(int width, int height, int tile_w, int tile_h) {
    std::vector<Rect> tiles;
    for (int y = 0; y < height; y += tile_h) {
        for (int x = 0; x < width; x += tile_w) {
            tiles.push_back({x, y, std::min(x + tile_w, width), std::min(y + tile_h, height)});
        }
    }
    return tiles;
}

Index3 camera_block(const render::BlockLayout& layout, render::Vec3 eye) {
    const render::Vec3 size = layout.block_world_size();
    const Index3 grid = layout.grid();
    Index3 c;
    for (int a = 0; a < 3; ++a) {
        double q = std::floor(eye[a] / size[a]);
        c[a] = q < -1 ? -1 : (q > double(grid[a]) ? grid[a] : static_cast<std::int64_t>(q));
    }
    return c;
}

std::int64_t manhattan_distance(const render::BlockLayout& layout, Index3 camera, std::int32_t id) {
    const Index3 b = layout.extent(id).coord;
    return std::llabs(b[0] - camera[0]) + std::llabs(b[1] - camera[1]) +
           std::llabs(b[2] - camera[2]);
}

std::vector<std::vector<std::int32_t>> visibility_orders(
    const render::BlockLayout& layout, const std::vector<Rect>& footprints,
    const std::vector<std::int32_t>& candidates, const std::vector<Rect>& tiles, int tile_w,
    int tile_h, render::Vec3 eye) {
    std::vector<std::vector<std::int32_t>> orders(tiles.size());
    if (tiles.empty()) return orders;
    const int tiles_x = (tiles.back().x1 + tile_w - 1) / tile_w;
    const Index3 camera = camera_block(layout, eye);
    // Sort the candidates once; appending in that order keeps every tile's list sorted.
    std::vector<std::pair<std::int64_t, std::int32_t>> keyed;
    keyed.reserve(candidates.size());
    for (std::int32_t id : candidates)
        keyed.emplace_back(manhattan_distance(layout, camera, id), id);
    std::sort(keyed.begin(), keyed.end());
    for (const auto& [distance, id] : keyed) {
        const Rect f = footprints[static_cast<size_t>(id)];
        if (f.empty()) continue;
        for (int ty = f.y0 / tile_h; ty * tile_h < f.y1; ++ty) {
            for (int tx = f.x0 / tile_w; tx * tile_w < f.x1; ++tx) {
                auto t = static_cast<size_t>(ty * tiles_x + tx);
                if (t < tiles.size() && !render::intersect(f, tiles[t]).empty()) {
                    orders[t].push_back(id);
                }
            }
        }
    }
    return orders;
}

}  // namespace tessera::composite
