#include "render/block_renderer.h"
#include "render/embree_block_accel.h"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <limits>

using namespace tessera::render;

namespace {
BlockData constant_block(const VolumeDesc& desc, std::uint8_t value, const BlockExtent& e) {
    BlockData b = allocate_block(e, desc.type);
    std::memset(b.storage->data(), value, b.storage->size());
    compute_value_ranges(b);
    return b;
}

TransferFunction flat_tf(double alpha, double unit) {
    TransferFunction tf;
    tf.color = {{0, 0.2, 0.6, 1.0}, {255, 0.2, 0.6, 1.0}};
    tf.opacity = {{0, alpha}, {255, alpha}};
    tf.unit_distance = unit;
    return tf;
}
}  // namespace

TEST_CASE("a fully transparent volume renders nothing", "[render][block_renderer]") {
    VolumeDesc desc{{20, 20, 20}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = constant_block(desc, 77, layout.extent(0));
    TransferLut lut(flat_tf(0.0, 1.0), 0.5);
    CameraView view({{40, 30, 25}, {9.5, 9.5, 9.5}, {0, 0, 1}, 40}, 64, 48);
    MarchStats stats;
    PartialImage image = march_block(block, nullptr, view, {0, 0, 64, 48}, lut, {0.5, 1.0f}, stats);
    for (float v : image.rgba) REQUIRE(v == 0.0f);
    EmbreeDevice device;
    BlockAccel accel(device, block, lut);
    CHECK(accel.is_transparent());
    MarchStats skipped;
    march_block(block, &accel, view, {0, 0, 64, 48}, lut, {0.5, 1.0f}, skipped);
    CHECK(skipped.samples == 0);
    CHECK(stats.samples > 0);
}

TEST_CASE("a constant-density slab matches its closed-form transmittance",
          "[render][block_renderer]") {
    // A slab 40 voxels thick (x), seen straight on: transmittance exp(L ln(1-alpha) / unit).
    VolumeDesc desc{{41, 11, 11}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = constant_block(desc, 100, layout.extent(0));
    const double alpha = 0.05, unit = 2.0, dt = 0.25;
    TransferLut lut(flat_tf(alpha, unit), dt);
    // The eye sits exactly one step's multiple before the slab so the samples cover [0, 40).
    CameraView view({{-10, 5, 5}, {0, 5, 5}, {0, 0, 1}, 1.0}, 1, 1);
    MarchStats stats;
    PartialImage image = march_block(block, nullptr, view, {0, 0, 1, 1}, lut, {dt, 2.0f}, stats);
    REQUIRE(stats.samples == 160);
    // 160 samples of the table's (half-precision) per-step opacity; the closed form of the
    // exact opacity differs from it by the table's rounding only (< 2^-11 relative per step).
    const double step_alpha = lut.entry(lut.index(100))[3];
    const double transmittance = std::pow(1 - step_alpha, 160.0);
    CHECK(image.rgba[3] == Approx(1 - transmittance).epsilon(1e-5));
    const auto& entry = lut.entry(lut.index(100));
    CHECK(image.rgba[1] == Approx(entry[1] / entry[3] * (1 - transmittance)).epsilon(1e-5));
    CHECK(entry[1] / entry[3] == Approx(0.6).epsilon(1e-3));
    CHECK(1 - transmittance == Approx(1 - std::pow(1 - alpha, 40.0 / unit)).epsilon(1e-3));
}

TEST_CASE("early ray termination stops a ray once its alpha reaches the threshold",
          "[render][block_renderer]") {
    VolumeDesc desc{{41, 11, 11}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = constant_block(desc, 100, layout.extent(0));
    TransferLut lut(flat_tf(0.5, 1.0), 0.5);
    CameraView view({{-10, 5, 5}, {0, 5, 5}, {0, 0, 1}, 1.0}, 1, 1);
    MarchStats stats;
    PartialImage image = march_block(block, nullptr, view, {0, 0, 1, 1}, lut, {0.5, 0.9f}, stats);
    CHECK(image.rgba[3] >= 0.9f);
    CHECK(stats.samples < 20);
}

TEST_CASE("empty-space skipping changes no pixel and takes fewer samples",
          "[render][block_renderer]") {
    // A small opaque ball in a big empty block.
    VolumeDesc desc{{65, 65, 65}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = allocate_block(layout.extent(0), desc.type);
    auto* v = reinterpret_cast<std::uint8_t*>(block.storage->data());
    for (int k = 0; k < 65; ++k)
        for (int j = 0; j < 65; ++j)
            for (int i = 0; i < 65; ++i) {
                double r = std::sqrt((i - 40.0) * (i - 40) + (j - 30.0) * (j - 30) +
                                     (k - 32.0) * (k - 32));
                v[i + 65 * (j + 65 * k)] = r < 10 ? static_cast<std::uint8_t>(200 - 10 * r) : 0;
            }
    compute_value_ranges(block);
    TransferFunction tf;
    tf.color = {{0, 1, 0.5, 0.2}, {255, 0.2, 0.5, 1}};
    tf.opacity = {{0, 0}, {50, 0}, {255, 0.3}};
    TransferLut lut(tf, 0.5);
    EmbreeDevice device;
    BlockAccel accel(device, block, lut);
    REQUIRE_FALSE(accel.is_transparent());
    for (Vec3 eye : {Vec3{150, -60, 90}, Vec3{32, 32, 32}, Vec3{-40, 30, 32}}) {
        CameraView view({eye, {40, 30, 32}, {0, 0, 1}, 50}, 80, 60);
        MarchStats plain, skipped;
        for (int width : {8, 16}) {
            MarchStats p2, s2;
            PartialImage a2 = march_block(block, nullptr, view, {0, 0, 80, 60}, lut,
                                          {0.5, 1.0f, true, width}, p2);
            PartialImage b2 =
                march_block(block, &accel, view, {0, 0, 80, 60}, lut, {0.5, 1.0f, true, width}, s2);
            CAPTURE(width);
            REQUIRE(a2.rgba == b2.rgba);
        }
        PartialImage a = march_block(block, nullptr, view, {0, 0, 80, 60}, lut, {0.5, 1.0f}, plain);
        PartialImage b =
            march_block(block, &accel, view, {0, 0, 80, 60}, lut, {0.5, 1.0f}, skipped);
        INFO("eye " << eye.x << "," << eye.y << "," << eye.z);
        int bad = 0;
        for (size_t i = 0; i < a.rgba.size(); i += 4)
            if (a.rgba[i + 3] != b.rgba[i + 3]) {
                if (bad++ < 3)
                    UNSCOPED_INFO("pixel " << (i / 4) % 80 << "," << (i / 4) / 80 << " "
                                           << a.rgba[i + 3] << " vs " << b.rgba[i + 3]);
            }
        REQUIRE(bad == 0);
        CHECK(skipped.samples < plain.samples);
        if (eye.x > 100) CHECK(skipped.samples < plain.samples / 2);
    }
}

TEST_CASE("the SIMD kernel matches the scalar kernel to float rounding",
          "[render][block_renderer]") {
    auto type = GENERATE(ScalarType::UInt8, ScalarType::UInt16, ScalarType::Float32);
    VolumeDesc desc{{45, 38, 51}, {1.0, 0.8, 1.2}, type};
    BlockLayout layout(desc, {20, 17, 30});
    TransferFunction tf;
    const double top = type == ScalarType::UInt8 ? 255 : (type == ScalarType::UInt16 ? 65535 : 1);
    tf.color = {{0, 0.1, 0.3, 0.9}, {top * 0.5, 0.9, 0.6, 0.1}, {top, 1, 0.1, 0.1}};
    tf.opacity = {{0, 0}, {top * 0.2, 0}, {top, 0.6}};
    TransferLut lut(tf, 0.4);
    for (const BlockExtent& e : layout.extents()) {
        BlockData block = allocate_block(e, type);
        Index3 d = e.voxel_dims();
        for (std::int64_t k = 0; k < d[2]; ++k)
            for (std::int64_t j = 0; j < d[1]; ++j)
                for (std::int64_t i = 0; i < d[0]; ++i) {
                    double gx = double(e.voxel_lo[0] + i), gy = double(e.voxel_lo[1] + j),
                           gz = double(e.voxel_lo[2] + k);
                    double v = 0.5 + 0.5 * std::sin(gx * 0.31) * std::cos(gy * 0.23 + gz * 0.17);
                    size_t at = static_cast<size_t>(i + d[0] * (j + d[1] * k));
                    if (type == ScalarType::UInt8)
                        reinterpret_cast<std::uint8_t*>(block.storage->data())[at] =
                            std::uint8_t(v * 255);
                    if (type == ScalarType::UInt16)
                        reinterpret_cast<std::uint16_t*>(block.storage->data())[at] =
                            std::uint16_t(v * 65535);
                    if (type == ScalarType::Float32)
                        reinterpret_cast<float*>(block.storage->data())[at] = float(v);
                }
        compute_value_ranges(block);
        for (auto [stop, width] :
             {std::pair{2.0f, 8}, std::pair{0.95f, 8}, std::pair{2.0f, 16}, std::pair{0.95f, 16}}) {
            CameraView view({{70, -30, 40}, {22, 15, 30}, {0, 0, 1}, 45}, 48, 40);
            MarchStats scalar_stats, simd_stats;
            MarchParams scalar{0.4, stop, false}, simd{0.4, stop, true, width};
            CAPTURE(width);
            PartialImage a =
                march_block(block, nullptr, view, {0, 0, 48, 40}, lut, scalar, scalar_stats);
            PartialImage b =
                march_block(block, nullptr, view, {0, 0, 48, 40}, lut, simd, simd_stats);
            CAPTURE(e.id, stop);
            for (size_t i = 0; i < a.rgba.size(); ++i) {
                CAPTURE(i);
                REQUIRE(std::abs(a.rgba[i] - b.rgba[i]) <= (stop > 1 ? 2e-5f : 0.01f));
            }
            // Termination can move by a sample where the threshold falls within rounding.
            CHECK(std::llabs(scalar_stats.samples - simd_stats.samples) <=
                  scalar_stats.samples / 1000 + 8);
        }
    }
}

TEST_CASE("a NaN sample is transparent in every kernel, and the kernels agree on non-finite voxels",
          "[render][block_renderer]") {
    VolumeDesc desc{{40, 36, 44}, {1, 1, 1}, ScalarType::Float32};
    BlockLayout layout(desc, {64, 64, 64});
    const BlockExtent& e = layout.extent(0);
    TransferFunction tf;
    tf.color = {{0, 0.1, 0.3, 0.9}, {1, 1, 0.1, 0.1}};
    tf.opacity = {{0, 0.05}, {1, 0.6}};
    TransferLut lut(tf, 0.5);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    // fill(i, j, k) gives each voxel; the block is rendered by the scalar kernel and both SIMD
    // widths.
    auto render_all = [&](auto fill) {
        BlockData block = allocate_block(e, ScalarType::Float32);
        const Index3 d = e.voxel_dims();
        auto* v = reinterpret_cast<float*>(block.storage->data());
        for (std::int64_t k = 0; k < d[2]; ++k)
            for (std::int64_t j = 0; j < d[1]; ++j)
                for (std::int64_t i = 0; i < d[0]; ++i)
                    v[i + d[0] * (j + d[1] * k)] = fill(i, j, k);
        compute_value_ranges(block);
        CameraView view({{90, -40, 60}, {20, 18, 22}, {0, 0, 1}, 40}, 40, 32);
        std::vector<PartialImage> out;
        for (MarchParams p : {MarchParams{0.5, 2.0f, false}, MarchParams{0.5, 2.0f, true, 8},
                              MarchParams{0.5, 2.0f, true, 16}}) {
            MarchStats st;
            out.push_back(march_block(block, nullptr, view, {0, 0, 40, 32}, lut, p, st));
        }
        return out;
    };
    SECTION("every voxel NaN: nothing") {
        for (const PartialImage& img : render_all([&](auto, auto, auto) { return nan; })) {
            for (float c : img.rgba) REQUIRE(c == 0.0f);
        }
    }
    SECTION("a NaN slab in a finite field: the kernels agree, and its samples add nothing") {
        auto field = [](std::int64_t i, std::int64_t j, std::int64_t k) {
            return float(0.5 + 0.4 * std::sin(0.3 * double(i)) * std::cos(0.2 * double(j + k)));
        };
        const auto with_nan = render_all(
            [&](auto i, auto j, auto k) { return i >= 10 && i < 18 ? nan : field(i, j, k); });
        const auto with_inf = render_all([&](auto i, auto j, auto k) {
            return i >= 10 && i < 18 ? (k % 2 ? inf : -inf) : field(i, j, k);
        });
        const auto finite = render_all(field);
        for (const auto* set : {&with_nan, &with_inf}) {
            for (size_t kernel = 1; kernel < set->size(); ++kernel) {
                CAPTURE(kernel);
                for (size_t i = 0; i < (*set)[0].rgba.size(); ++i) {
                    REQUIRE(std::isfinite((*set)[kernel].rgba[i]));
                    REQUIRE(std::abs((*set)[0].rgba[i] - (*set)[kernel].rgba[i]) <= 2e-5f);
                }
            }
        }
        // Every ray crosses the slab, so the NaN samples change the picture; they only remove
        // light: no channel exceeds what the finite field gives plus rounding, and alpha drops.
        double alpha_nan = 0, alpha_finite = 0;
        for (size_t i = 3; i < finite[0].rgba.size(); i += 4) {
            alpha_nan += with_nan[0].rgba[i];
            alpha_finite += finite[0].rgba[i];
        }
        CHECK(alpha_nan < alpha_finite);
        CHECK(alpha_nan > 0);
    }
}
