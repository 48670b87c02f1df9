#include "composite/in_situ.h"

#include "composite/blend.h"
#include "composite/mpi_transport.h"
#include "runtime/check.h"
#include "runtime/input_error.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <thread>
#include <utility>

namespace tessera::composite {
namespace {

bool contains(const AppBlock& b, const render::BlockExtent& e) {
    for (int a = 0; a < 3; ++a) {
        if (b.array_lo[a] > e.voxel_lo[a] || b.array_lo[a] + b.array_dims[a] < e.voxel_hi[a])
            return false;
    }
    return true;
}

bool is_exact(const AppBlock& b, const render::BlockExtent& e) {
    return b.array_lo == e.voxel_lo && b.array_dims == e.voxel_dims();
}

}  // namespace

InSituRenderer::InSituRenderer(long long comm_f, const render::VolumeDesc& volume,
                               render::Index3 block_size, InSituOptions options)
    : options_(options), layout_(volume, block_size, "InSituRenderer block_size") {
    render::validate(volume, "InSituRenderer volume");
    if (options_.threads < 0) {
        throw InputError(fmt::format("InSituOptions::threads = {}; expected 0 (all cores) or more",
                                     options_.threads));
    }
    const int threads = options_.threads > 0 ? options_.threads : runtime::available_cores();
    // No trace: nothing takes the events here, and a long simulation would grow them without
    // bound (one per task and frame).
    scheduler_ =
        std::make_unique<runtime::Scheduler>(runtime::Scheduler::Config{threads, false, 0});
    // The window holds the largest frame seen so far; a larger image later falls back to
    // two-sided tiles for that frame (the transport checks), so size it for 1920x1080.
    const std::size_t window = options_.one_sided_tiles ? std::size_t(1920) * 1080 * 4 : 0;
    transport_ = std::make_unique<MpiTransport>(comm_f, window, options_.output_rank);
    if (options_.output_rank < 0 || options_.output_rank >= transport_->num_ranks()) {
        throw InputError(fmt::format("InSituOptions::output_rank = {}; expected a rank in [0, {})",
                                     options_.output_rank, transport_->num_ranks()));
    }
    device_ = std::make_unique<render::EmbreeDevice>();
}

InSituRenderer::~InSituRenderer() {
    if (in_flight_.valid()) {
        try {
            in_flight_.get();
        } catch (...) {
            // The frame's error was the caller's to fetch; destruction must not throw.
        }
    }
}

int InSituRenderer::rank() const { return transport_->rank(); }
int InSituRenderer::num_ranks() const { return transport_->num_ranks(); }

void InSituRenderer::set_blocks(std::vector<AppBlock> blocks) {
    std::vector<bool> seen(static_cast<size_t>(layout_.num_blocks()), false);
    for (const AppBlock& b : blocks) {
        if (b.id < 0 || b.id >= layout_.num_blocks()) {
            throw InputError(fmt::format("AppBlock id {} outside the layout's {} blocks", b.id,
                                         layout_.num_blocks()));
        }
        if (seen[static_cast<size_t>(b.id)])
            throw InputError(fmt::format("AppBlock {} given twice", b.id));
        seen[static_cast<size_t>(b.id)] = true;
        if (!b.data) throw InputError(fmt::format("AppBlock {}: data is null", b.id));
        const render::BlockExtent& e = layout_.extent(b.id);
        if (!contains(b, e)) {
            throw InputError(
                fmt::format("AppBlock {}: the array [{}, {}, {}] + [{}, {}, {}] does not contain "
                            "the block's voxels "
                            "[{}, {}, {}] .. [{}, {}, {}) (ghosts included)",
                            b.id, b.array_lo[0], b.array_lo[1], b.array_lo[2], b.array_dims[0],
                            b.array_dims[1], b.array_dims[2], e.voxel_lo[0], e.voxel_lo[1],
                            e.voxel_lo[2], e.voxel_hi[0], e.voxel_hi[1], e.voxel_hi[2]));
        }
    }
    blocks_ = std::move(blocks);
}

FrameSettings InSituRenderer::default_settings() const {
    FrameSettings s;
    const render::VolumeDesc& v = layout_.volume();
    s.camera = render::framing_camera(v.world_extent(), 30);
    s.step_world = 0.5 * std::min({v.spacing.x, v.spacing.y, v.spacing.z});
    s.termination_alpha = 0.99f;
    s.opacity_threshold = 0.99f;
    return s;
}

std::vector<render::BlockData> InSituRenderer::snapshot(bool copy) const {
    std::vector<render::BlockData> out;
    const render::ScalarType type = layout_.volume().type;
    const auto vb = static_cast<std::int64_t>(render::scalar_size(type));
    for (const AppBlock& b : blocks_) {
        const render::BlockExtent& e = layout_.extent(b.id);
        render::BlockData block;
        if (!copy && is_exact(b, e)) {
            // Zero-copy: the application's array is the block (no SIMD padding after it).
            block.extent = e;
            block.type = type;
            block.data = static_cast<const std::byte*>(b.data);
            block.padded = b.padded;
        } else {
            block = render::allocate_block(e, type, false);
            const render::Index3 d = e.voxel_dims();
            const auto* src = static_cast<const std::byte*>(b.data);
            for (std::int64_t k = 0; k < d[2]; ++k) {
                for (std::int64_t j = 0; j < d[1]; ++j) {
                    const std::int64_t from =
                        (e.voxel_lo[0] - b.array_lo[0]) +
                        b.array_dims[0] * ((e.voxel_lo[1] + j - b.array_lo[1]) +
                                           b.array_dims[1] * (e.voxel_lo[2] + k - b.array_lo[2]));
                    std::memcpy(block.storage->data() + (j + d[1] * k) * d[0] * vb, src + from * vb,
                                static_cast<size_t>(d[0] * vb));
                }
            }
        }
        render::compute_value_ranges(block);
        out.push_back(std::move(block));
    }
    return out;
}

FrameResult InSituRenderer::render_blocks(std::vector<render::BlockData> blocks,
                                          const FrameSettings& settings) {
    // Who owns which block: gathered, and checked the same way on every rank.
    std::vector<std::byte> mine(blocks.size() * sizeof(std::int32_t));
    for (size_t i = 0; i < blocks.size(); ++i)
        std::memcpy(mine.data() + i * 4, &blocks[i].extent.id, 4);
    std::vector<std::int32_t> owners(static_cast<size_t>(layout_.num_blocks()), -1);
    const std::vector<std::vector<std::byte>> all = transport_->all_gather(mine);
    for (size_t r = 0; r < all.size(); ++r) {
        for (size_t off = 0; off + 4 <= all[r].size(); off += 4) {
            std::int32_t id;
            std::memcpy(&id, all[r].data() + off, 4);
            std::int32_t& owner = owners[static_cast<size_t>(id)];
            if (owner >= 0) {
                throw InputError(
                    fmt::format("block {} was handed over by rank {} and by rank {}; each block "
                                "belongs to exactly one rank",
                                id, owner, r));
            }
            owner = static_cast<std::int32_t>(r);
        }
    }
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        if (owners[static_cast<size_t>(id)] < 0) {
            const render::BlockExtent& e = layout_.extent(id);
            throw InputError(
                fmt::format("block {} (grid coordinate [{}, {}, {}]) was handed over by no rank; "
                            "every block of the layout needs an owner",
                            id, e.coord[0], e.coord[1], e.coord[2]));
        }
    }
    // A renderer per frame: the ranges and hulls follow the new data. It starts at this frame's
    // number, so late packets of the previous frames are dropped.
    FrameRenderer renderer(layout_, std::move(owners), std::move(blocks), *transport_, *scheduler_,
                           *device_, options_.output_rank, next_frame_);
    {
        std::lock_guard lock(spare_mutex_);
        if (!spare_.empty()) renderer.recycle(std::exchange(spare_, {}));
    }
    FrameResult result = renderer.render_frame(next_frame_, settings);
    ++next_frame_;
    return result;
}

FrameResult InSituRenderer::render(const FrameSettings& settings) {
    if (in_flight_.valid()) in_flight_.get();
    return render_blocks(snapshot(false), settings);
}

std::future<FrameResult> InSituRenderer::render_async(const FrameSettings& settings) {
    if (in_flight_.valid()) in_flight_.get();
    std::vector<render::BlockData> blocks = snapshot(true);
    std::promise<FrameResult> promise;
    std::future<FrameResult> result = promise.get_future();
    in_flight_ = std::async(std::launch::async, [this, settings, blocks = std::move(blocks),
                                                 promise = std::move(promise)]() mutable {
        try {
            promise.set_value(render_blocks(std::move(blocks), settings));
        } catch (...) {
            promise.set_exception(std::current_exception());
        }
        return FrameResult{};
    });
    return result;
}

void InSituRenderer::recycle(std::vector<float>&& rgba) {
    if (!is_output_rank() || rgba.empty()) return;
    std::lock_guard lock(spare_mutex_);
    spare_ = std::move(rgba);
}

std::vector<std::uint8_t> to_rgb8(const std::vector<float>& rgba, std::array<float, 3> background) {
    std::vector<std::uint8_t> rgb(rgba.size() / 4 * 3);
    over_background_rgb8(rgba.data(), static_cast<std::int64_t>(rgba.size() / 4), background,
                         rgb.data());
    return rgb;
}

}  // namespace tessera::composite
