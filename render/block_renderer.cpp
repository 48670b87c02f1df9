#include "render/block_renderer.h"

#include "render/detail/ray_kernel.h"
#include "render/sample_range.h"
#include "runtime/check.h"

#include <algorithm>
#include <cmath>

namespace tessera::render {
namespace {

// Rays are marched in packets of kPacket x kPacket pixels, kTurnSamples samples per turn, so
// neighbouring rays reuse each other's cache lines (a ray alone streams through the block), and
// each ray's next turn is prefetched by the SIMD kernels while the others march.
constexpr int kPacket = 4;
constexpr int kRays = kPacket * kPacket;

// What marching through one block needs, computed once per call.
struct BlockMarch {
    const BlockData* block = nullptr;
    const BlockAccel* accel = nullptr;
    Rect rect;  // the pixels whose rays may meet the block's content
    Box3 content;  // where the block's samples may add anything (BlockAccel::content_box)
    bool narrow = false;  // content is smaller than the block's box
    detail::RaySegment seg{};  // the block's fields; the ray's are set per ray
    Vec3 inv_spacing;
    float o[3] = {0, 0, 0};
    detail::RayKernel kernel = nullptr;
    bool shaded = false;
    detail::ShadeView shade{};  // when shaded
};

// `shading` in the voxel-index space of a block with `spacing` (detail::ShadeView).
detail::ShadeView shade_view(const Shading& shading, const Vec3& spacing, const TransferLut& lut) {
    detail::ShadeView v{};
    double min_spacing = spacing[0];
    for (int a = 0; a < 3; ++a) {
        v.light[a] = static_cast<float>(shading.to_light()[a] / spacing[a]);
        v.halfway[a] = static_cast<float>(shading.halfway()[a] / spacing[a]);
        v.view[a] = static_cast<float>(shading.view()[a] / spacing[a]);
        v.inv_spacing2[a] = static_cast<float>(1.0 / (spacing[a] * spacing[a]));
        min_spacing = std::min(min_spacing, spacing[a]);
    }
    v.ambient = shading.ambient();
    v.diffuse = shading.diffuse();
    v.specular = shading.specular();
    // The kernels' g is twice the derivative per voxel, times the table's entries per scalar
    // unit: |grad f| * lut.scale() * min_spacing (table entries per voxel) >= kMinGradient
    // means |g / spacing|^2 >= this, a constant of the spacing only.
    v.gradient_scale = lut.scale();
    const double bound = 2.0 * double(kMinGradient) / min_spacing;
    v.min_gradient2 = static_cast<float>(bound * bound);
    v.specular_table = shading.specular_table();
    return v;
}

BlockMarch setup(const RunBlock& b, const CameraView& view, const MarchParams& params,
                 const TransferLut& lut) {
    BlockMarch m;
    m.block = b.block;
    m.accel = b.accel;
    m.rect = b.rect;
    const BlockData& block = *b.block;
    const BlockExtent& e = block.extent;
    m.content = b.accel ? b.accel->content_box() : e.world;
    for (int a = 0; a < 3; ++a) {
        m.narrow = m.narrow || m.content.lo[a] > e.world.lo[a] || m.content.hi[a] < e.world.hi[a];
    }
    // Rays that miss the content cannot take light here.
    if (m.narrow) m.rect = intersect(m.rect, view.footprint(m.content));
    const Index3 vd = e.voxel_dims();
    m.seg.data = block.data;
    m.seg.stride_y = vd[0];
    m.seg.stride_z = vd[0] * vd[1];
    if (b.accel) {
        static_assert(kMacroCellSize == 8, "the kernels find a sample's macro-cell with >> 3");
        m.seg.opaque = b.accel->opaque_cells();
        m.seg.macro_x = static_cast<int>(block.macro_grid[0]);
        m.seg.macro_y = static_cast<int>(block.macro_grid[1]);
    }
    Vec3 spacing;
    for (int a = 0; a < 3; ++a) {
        m.seg.lo[a] = static_cast<int>(e.cell_lo[a] - e.voxel_lo[a]);
        m.seg.hi[a] = static_cast<int>(e.cell_hi[a] - 1 - e.voxel_lo[a]);
        spacing[a] = (e.world.hi[a] - e.world.lo[a]) / double(e.cell_hi[a] - e.cell_lo[a]);
        m.inv_spacing[a] = 1.0 / spacing[a];
        m.seg.last[a] = static_cast<int>(vd[a] - 1);
    }
    m.shaded = params.shading != nullptr;
    if (m.shaded) m.shade = shade_view(*params.shading, spacing, lut);
    // The SIMD kernels index voxels with 32-bit offsets and read past the last voxel.
    const std::int64_t bytes =
        vd[0] * vd[1] * vd[2] * static_cast<std::int64_t>(scalar_size(block.type));
    // Widest first: AVX-512, then AVX2, then the portable scalar kernel.
    if (params.simd && block.padded && bytes < (std::int64_t(1) << 30)) {
        if (params.max_simd_width >= 16) m.kernel = detail::avx512_kernel(block.type, m.shaded);
        if (!m.kernel) m.kernel = detail::avx2_kernel(block.type, m.shaded);
    }
    if (!m.kernel) m.kernel = detail::scalar_kernel(block.type, m.shaded);
    // Voxel-index coordinates of sample k = 0 (the eye) relative to the block's first stored
    // voxel: positions are o + k*d whatever a range begins at, so skipping samples never moves
    // the others (bit-identical images with and without skipping).
    const Vec3 eye = view.eye();
    for (int a = 0; a < 3; ++a) {
        m.o[a] = static_cast<float>(eye[a] / spacing[a] - double(e.voxel_lo[a]));
    }
    return m;
}

// The packet's rays: pixel, direction, and the state the blocks so far left.
struct Packet {
    int count = 0;
    int px[kRays], py[kRays];
    Vec3 dirs[kRays];
    Vec3 inv_dirs[kRays];
    float* pixels[kRays];
    detail::RayState states[kRays];
    bool alive[kRays];
};

// Marches the packet's live rays that meet block `m` through it, front to back. Returns the
// number of rays that owned samples of it.
int march_packet(const BlockMarch& m, Packet& p, const CameraView& view,
                 const detail::LutView& table, const MarchParams& params, std::int64_t& samples) {
    detail::LutView lut = table;
    if (m.shaded) lut.shade = &m.shade;
    const Vec3 eye = view.eye();
    const double dt = params.step_world;
    const Box3& box = m.block->extent.world;
    // Sample ranges of the rays in the block's rectangle, then one hull query for all of them.
    int index[kRays];
    Vec3 dirs[kRays];
    SampleRange ranges[kRays];
    int count = 0;
    for (int i = 0; i < p.count; ++i) {
        if (!p.alive[i] || p.px[i] < m.rect.x0 || p.px[i] >= m.rect.x1 || p.py[i] < m.rect.y0 ||
            p.py[i] >= m.rect.y1) {
            continue;
        }
        SampleRange r;
        if (m.narrow) {
            // The content box first: most rays through an edge block's empty part miss it.
            const SampleRange c = sample_range(eye, p.dirs[i], p.inv_dirs[i], m.content, dt);
            if (c.empty()) continue;
            r = sample_range(eye, p.dirs[i], p.inv_dirs[i], box, dt);
            // Samples outside the content add exactly nothing; two of margin for rounding.
            r.begin = std::max(r.begin, c.begin - 2);
            r.end = std::min(r.end, c.end + 2);
        } else {
            r = sample_range(eye, p.dirs[i], p.inv_dirs[i], box, dt);
        }
        if (r.empty()) continue;
        index[count] = i;
        dirs[count] = p.dirs[i];
        ranges[count] = r;
        ++count;
    }
    if (count == 0) return 0;
    if (m.accel) m.accel->clip(eye, dirs, dt, ranges, count);
    detail::RaySegment segs[kRays];
    int marching[kRays];
    int active = 0;
    for (int j = 0; j < count; ++j) {
        if (ranges[j].empty()) continue;
        detail::RaySegment& s = segs[active];
        s = m.seg;
        for (int a = 0; a < 3; ++a) {
            s.o[a] = m.o[a];
            s.d[a] = static_cast<float>(dt * dirs[j][a] * m.inv_spacing[a]);
        }
        s.begin = ranges[j].begin;
        s.end = ranges[j].end;
        // The ray goes on from where the block in front left it.
        detail::RayState& st = p.states[index[j]];
        st.k = -1;
        st.done = false;
        marching[active++] = index[j];
    }
    for (int live = active; live > 0;) {
        live = 0;
        for (int i = 0; i < active; ++i) {
            detail::RayState& st = p.states[marching[i]];
            if (st.done) continue;
            const std::int64_t k = st.k < 0 ? segs[i].begin : st.k;
            m.kernel(segs[i], lut, params.termination_alpha, k + detail::kTurnSamples, st);
            live += !st.done;
        }
    }
    for (int i = 0; i < active; ++i) {
        detail::RayState& st = p.states[marching[i]];
        samples += st.samples;
        st.samples = 0;
        // Between blocks a ray is its colour and alpha, as in a pixel of `rays`: the next block
        // starts from transmittance 1 - alpha whether it is marched in this call, in another
        // task or on another rank, so where runs and ranks split a chain changes no bit.
        st.transmittance = 1.0f - st.alpha;
        p.alive[marching[i]] = st.alpha < params.termination_alpha;
    }
    return active;
}

}  // namespace

PartialImage march_block(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                         Rect rect, const TransferLut& lut, const MarchParams& params,
                         MarchStats& stats) {
    PartialImage image(rect);
    continue_rays(block, accel, view, rect, lut, params, image, stats);
    return image;
}

void continue_rays(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                   Rect rect, const TransferLut& lut, const MarchParams& params, PartialImage& rays,
                   MarchStats& stats) {
    const RunBlock one{&block, accel, rect};
    continue_rays(&one, 1, view, lut, params, rays, stats);
}

void continue_rays(const RunBlock* blocks, int num_blocks, const CameraView& view,
                   const TransferLut& lut, const MarchParams& params, PartialImage& rays,
                   MarchStats& stats, bool* reached) {
    std::vector<BlockMarch> marches;
    std::vector<int> reach_index;  // marches[i] is blocks[reach_index[i]]
    Rect all;
    for (int b = 0; b < num_blocks; ++b) {
        if (reached) reached[b] = false;
        if (blocks[b].rect.empty()) continue;
        TESSERA_CHECK(contains(rays.rect, blocks[b].rect), "rays {} do not cover {}", rays.rect,
                      blocks[b].rect);
        marches.push_back(setup(blocks[b], view, params, lut));
        reach_index.push_back(b);
        all = unite(all, blocks[b].rect);
    }
    if (marches.empty()) return;
    const detail::LutView lut_view{lut.data(), lut.packed(), lut.scale(), lut.offset(),
                                   float(TransferLut::kLutSize - 1)};
    std::int64_t samples = 0, owned = 0;
    Packet p;
    std::vector<int> row_blocks;  // the blocks whose rectangle meets the packet row
    for (int py0 = all.y0; py0 < all.y1; py0 += kPacket) {
        row_blocks.clear();
        for (size_t b = 0; b < marches.size(); ++b) {
            if (marches[b].rect.y0 < py0 + kPacket && marches[b].rect.y1 > py0) {
                row_blocks.push_back(static_cast<int>(b));
            }
        }
        for (int px0 = all.x0; px0 < all.x1; px0 += kPacket) {
            p.count = 0;
            for (int py = py0; py < std::min(py0 + kPacket, all.y1); ++py) {
                float* row = rays.row(py) + (px0 - rays.rect.x0) * 4;
                for (int px = px0; px < std::min(px0 + kPacket, all.x1); ++px, row += 4) {
                    // A ray that stopped in a block in front goes no further.
                    if (!(row[3] < params.termination_alpha)) continue;
                    const int i = p.count++;
                    p.px[i] = px, p.py[i] = py;
                    p.pixels[i] = row;
                    p.dirs[i] = view.ray_direction(px, py);
                    for (int a = 0; a < 3; ++a) p.inv_dirs[i][a] = 1.0 / p.dirs[i][a];
                    detail::RayState& st = p.states[i];
                    st = detail::RayState{};
                    st.r = row[0], st.g = row[1], st.b = row[2], st.alpha = row[3];
                    st.transmittance = 1.0f - row[3];
                    p.alive[i] = true;
                }
            }
            if (p.count == 0) continue;
            for (int b : row_blocks) {
                // Most blocks of a run cover a few of its packets only.
                if (marches[size_t(b)].rect.x0 >= px0 + kPacket ||
                    marches[size_t(b)].rect.x1 <= px0) {
                    continue;
                }
                const int n = march_packet(marches[size_t(b)], p, view, lut_view, params, samples);
                owned += n;
                if (reached && n > 0) reached[reach_index[size_t(b)]] = true;
                if (n > 0 && std::none_of(p.alive, p.alive + p.count, [](bool a) { return a; }))
                    break;
            }
            for (int i = 0; i < p.count; ++i) {
                float* out = p.pixels[i];
                const detail::RayState& st = p.states[i];
                out[0] = st.r, out[1] = st.g, out[2] = st.b, out[3] = st.alpha;
            }
        }
    }
    stats.samples += samples;
    stats.rays += owned;
}

}  // namespace tessera::render
