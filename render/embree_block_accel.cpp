#include "render/embree_block_accel.h"

#include "runtime/check.h"

#include <embree3/rtcore.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera::render {
namespace {

thread_local std::string g_embree_error;

void on_embree_error(void*, RTCError code, const char* message) {
    // Embree calls this from inside its API; record and throw after the call returns (throwing
    // through Embree's C frames is not allowed).
    g_embree_error = fmt::format("Embree error {}: {}", static_cast<int>(code),
                                 message ? message : "(no message)");
}

void check_device(RTCDevice device, const char* what) {
    RTCError code = rtcGetDeviceError(device);
    if (code != RTC_ERROR_NONE) {
        std::string message = g_embree_error.empty()
                                  ? fmt::format("error {}", static_cast<int>(code))
                                  : g_embree_error;
        g_embree_error.clear();
        throw std::runtime_error(fmt::format("{} failed: {}", what, message));
    }
}

// A committed scene of one quad geometry (`vertices`: x, y, z per corner; `indices`: 4 corners
// per quad). Throws with Embree's message, having released what it made, if Embree fails.
RTCScene commit_quads(RTCDevice device, const std::vector<float>& vertices,
                      const std::vector<unsigned>& indices) {
    RTCScene scene = rtcNewScene(device);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_MEDIUM);
    RTCGeometry geometry = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_QUAD);
    auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0,
                                                           RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                           vertices.size() / 3));
    auto* ib = static_cast<unsigned*>(
        rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4,
                                4 * sizeof(unsigned), indices.size() / 4));
    try {
        check_device(device, "rtcSetNewGeometryBuffer");
    } catch (...) {
        rtcReleaseGeometry(geometry);
        rtcReleaseScene(scene);
        throw;
    }
    std::copy(vertices.begin(), vertices.end(), vb);
    std::copy(indices.begin(), indices.end(), ib);
    rtcCommitGeometry(geometry);
    rtcAttachGeometry(scene, geometry);
    rtcReleaseGeometry(geometry);
    rtcCommitScene(scene);
    try {
        check_device(device, "rtcCommitScene");
    } catch (...) {
        rtcReleaseScene(scene);
        throw;
    }
    return scene;
}

}  // namespace

EmbreeDevice::EmbreeDevice() {
    // One builder thread: Embree's own pool must not compete with Tessera's workers.
    RTCDevice device = rtcNewDevice("threads=1,set_affinity=0");
    if (!device) {
        throw std::runtime_error(fmt::format("rtcNewDevice failed: error {}",
                                             static_cast<int>(rtcGetDeviceError(nullptr))));
    }
    rtcSetDeviceErrorFunction(device, on_embree_error, nullptr);
    device_ = device;
    // Embree's first scene commit initialises its task system, which loads a library (TBB's
    // libirml) and so waits on the dynamic loader's lock. Made here, on the thread that sets up,
    // that is not a render's: a first render whose commit waited behind the image writer's
    // thread loading OpenImageIO (~260 libraries) took 0.55 s instead of 15 ms, and held back
    // the output rank's first frame by as much (jet1024.toml offline at np 2; the other rank
    // then ran a frame ahead for five frames).
    try {
        rtcReleaseScene(commit_quads(device, {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0}, {0, 1, 2, 3}));
    } catch (...) {
        rtcReleaseDevice(device);  // not made yet: the destructor does not run
        throw;
    }
}

EmbreeDevice::~EmbreeDevice() { rtcReleaseDevice(static_cast<RTCDevice>(device_)); }

BlockAccel::BlockAccel(const EmbreeDevice& device, const BlockData& block, const TransferLut& lut)
    : block_(block) {
    const Index3 g = block.macro_grid;
    num_cells_ = static_cast<std::int64_t>(block.macro_ranges.size());
    for (int a = 0; a < 3; ++a) {
        const BlockExtent& e = block.extent;
        macro_per_world_[a] = double(e.cell_hi[a] - e.cell_lo[a]) /
                              (e.world.hi[a] - e.world.lo[a]) / double(kMacroCellSize);
    }
    opaque_.assign(block.macro_ranges.size() + 3, 0);  // 3 bytes of padding for 32-bit gathers
    for (size_t m = 0; m < block.macro_ranges.size(); ++m) {
        const ValueRange& r = block.macro_ranges[m];
        opaque_[m] = lut.is_transparent(r.min, r.max) ? 0 : 1;
        num_opaque_ += opaque_[m];
    }
    content_box_ = block.extent.world;
    if (num_opaque_ == 0 || num_opaque_ == num_cells_) return;
    compute_content_box();

    auto opaque_at = [&](std::int64_t i, std::int64_t j, std::int64_t k) {
        if (i < 0 || j < 0 || k < 0 || i >= g[0] || j >= g[1] || k >= g[2]) return true;
        return opaque_[static_cast<size_t>(i + g[0] * (j + g[1] * k))] != 0;
    };
    const BlockExtent& e = block.extent;
    const Vec3 s{(e.world.hi.x - e.world.lo.x) / double(e.cell_hi[0] - e.cell_lo[0]),
                 (e.world.hi.y - e.world.lo.y) / double(e.cell_hi[1] - e.cell_lo[1]),
                 (e.world.hi.z - e.world.lo.z) / double(e.cell_hi[2] - e.cell_lo[2])};
    auto plane = [&](int axis, std::int64_t m) {
        std::int64_t cell = std::min(e.cell_lo[axis] + m * kMacroCellSize, e.cell_hi[axis]);
        return static_cast<float>(cell * s[axis]);
    };
    std::vector<float> vertices;
    std::vector<unsigned> indices;
    // Quads are widened by a small fraction in-plane so that neighbouring faces overlap and no
    // ray slips through a crack between two of them.
    for (std::int64_t k = 0; k < g[2]; ++k) {
        for (std::int64_t j = 0; j < g[1]; ++j) {
            for (std::int64_t i = 0; i < g[0]; ++i) {
                if (!opaque_at(i, j, k)) continue;
                const std::int64_t m[3] = {i, j, k};
                for (int axis = 0; axis < 3; ++axis) {
                    for (int side = 0; side < 2; ++side) {
                        std::int64_t n[3] = {i, j, k};
                        n[axis] += side ? 1 : -1;
                        if (n[axis] < 0 || n[axis] >= g[axis] || opaque_at(n[0], n[1], n[2]))
                            continue;
                        int u = (axis + 1) % 3, v = (axis + 2) % 3;
                        float w = plane(axis, m[axis] + side);
                        float u0 = plane(u, m[u]), u1 = plane(u, m[u] + 1);
                        float v0 = plane(v, m[v]), v1 = plane(v, m[v] + 1);
                        float eu = 1e-3f * (u1 - u0), ev = 1e-3f * (v1 - v0);
                        u0 -= eu, u1 += eu, v0 -= ev, v1 += ev;
                        const float corners[4][2] = {{u0, v0}, {u1, v0}, {u1, v1}, {u0, v1}};
                        auto base = static_cast<unsigned>(vertices.size() / 3);
                        for (const auto& c : corners) {
                            float p[3];
                            p[axis] = w, p[u] = c[0], p[v] = c[1];
                            vertices.insert(vertices.end(), p, p + 3);
                        }
                        for (unsigned q = 0; q < 4; ++q) indices.push_back(base + q);
                    }
                }
            }
        }
    }
    scene_ = commit_quads(static_cast<RTCDevice>(device.handle()), vertices, indices);
}

void BlockAccel::compute_content_box() {
    const Index3 g = block_.macro_grid;
    std::int64_t lo[3] = {g[0], g[1], g[2]}, hi[3] = {-1, -1, -1};
    for (std::int64_t k = 0; k < g[2]; ++k) {
        for (std::int64_t j = 0; j < g[1]; ++j) {
            for (std::int64_t i = 0; i < g[0]; ++i) {
                if (!opaque_[static_cast<size_t>(i + g[0] * (j + g[1] * k))]) continue;
                const std::int64_t m[3] = {i, j, k};
                for (int a = 0; a < 3; ++a)
                    lo[a] = std::min(lo[a], m[a]), hi[a] = std::max(hi[a], m[a]);
            }
        }
    }
    // The non-transparent macro-cells' bounds, one cell wider on each side (float positions of
    // samples near a face may fall either way), within the block.
    const BlockExtent& e = block_.extent;
    for (int a = 0; a < 3; ++a) {
        const double cell = (e.world.hi[a] - e.world.lo[a]) / double(e.cell_hi[a] - e.cell_lo[a]);
        const std::int64_t c0 = e.cell_lo[a] + lo[a] * kMacroCellSize - 1;
        const std::int64_t c1 =
            std::min(e.cell_lo[a] + (hi[a] + 1) * kMacroCellSize, e.cell_hi[a]) + 1;
        content_box_.lo[a] = std::max(e.world.lo[a], double(c0) * cell);
        content_box_.hi[a] = std::min(e.world.hi[a], double(c1) * cell);
    }
}

BlockAccel::~BlockAccel() {
    if (scene_) rtcReleaseScene(static_cast<RTCScene>(scene_));
}

bool BlockAccel::macro_is_opaque_at(Vec3 p) const {
    // A point within rounding of a macro-cell face may be given either cell: clip() keeps two
    // samples of margin wherever it trusts this answer.
    const Index3 g = block_.macro_grid;
    std::int64_t m[3];
    for (int a = 0; a < 3; ++a) {
        const double c = (p[a] - block_.extent.world.lo[a]) * macro_per_world_[a];
        // Truncation differs from floor only below 0, which the clamp maps to 0 either way.
        m[a] = std::clamp<std::int64_t>(static_cast<std::int64_t>(c), 0, g[a] - 1);
    }
    return opaque_[static_cast<size_t>(m[0] + g[0] * (m[1] + g[1] * m[2]))] != 0;
}

void BlockAccel::clip(Vec3 eye, Vec3 dir, double dt, SampleRange& range) const {
    clip(eye, &dir, dt, &range, 1);
}

void BlockAccel::clip(Vec3 eye, const Vec3* dirs, double dt, SampleRange* ranges, int count) const {
    TESSERA_CHECK(count >= 0 && count <= 16, "clip: {} rays in a packet of 16", count);
    if (scene_ == nullptr) {
        if (num_opaque_ == 0) std::fill(ranges, ranges + count, SampleRange{});
        return;
    }
    alignas(64) RTCRayHit16 hits;
    alignas(64) int valid[16] = {};
    double t_first[16], t_last[16];
    bool any = false;
    for (int i = 0; i < count; ++i) {
        const SampleRange& r = ranges[i];
        if (r.empty() || r.end - r.begin < 24) continue;  // short segments are cheaper to march
        t_first[i] = double(r.begin) * dt;
        t_last[i] = double(r.end - 1) * dt;
        if (macro_is_opaque_at(eye + dirs[i] * t_first[i])) continue;
        valid[i] = -1;
        any = true;
        hits.ray.org_x[i] = float(eye.x), hits.ray.org_y[i] = float(eye.y),
        hits.ray.org_z[i] = float(eye.z);
        hits.ray.dir_x[i] = float(dirs[i].x), hits.ray.dir_y[i] = float(dirs[i].y),
        hits.ray.dir_z[i] = float(dirs[i].z);
        hits.ray.tnear[i] = float(t_first[i]);
        hits.ray.tfar[i] = float(t_last[i] + dt);
        hits.ray.time[i] = 0;
        hits.ray.mask[i] = ~0u;
        hits.ray.id[i] = unsigned(i);
        hits.ray.flags[i] = 0;
        hits.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
        hits.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    if (!any) return;
    // Hull faces can be missed by float rounding at grazing angles; every case that would skip
    // more than the hit says keeps two samples of margin and never trusts a contradicting miss.
    // Trailing empty space is left to the kernels' macro-cell test (a few ns per chunk of
    // samples): most rays end opaque before it, and for them a backward query is wasted.
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    rtcIntersect16(valid, static_cast<RTCScene>(scene_), &context, &hits);
    const double margin = 2 * dt;
    for (int i = 0; i < count; ++i) {
        if (!valid[i]) continue;
        if (hits.hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) {
            if (!macro_is_opaque_at(eye + dirs[i] * t_last[i])) ranges[i] = SampleRange{};
            continue;
        }
        auto k = static_cast<std::int64_t>(std::floor((double(hits.ray.tfar[i]) - margin) / dt));
        ranges[i].begin = std::max(ranges[i].begin, k);
    }
}

}  // namespace tessera::render
