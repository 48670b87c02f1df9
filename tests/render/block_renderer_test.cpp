#include "render/block_renderer.h"
#include "render/embree_block_accel.h"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>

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

TEST_CASE("a constant-density slab matches its closed-form transmittance", "[render][block_renderer]") {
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
    const double transmittance = std::pow(1 - alpha, 40.0 / unit);
    CHECK(image.rgba[3] == Approx(1 - transmittance).epsilon(1e-5));
    CHECK(image.rgba[1] == Approx(0.6 * (1 - transmittance)).epsilon(1e-5));
}

TEST_CASE("early ray termination stops a ray once its alpha reaches the threshold", "[render][block_renderer]") {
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

TEST_CASE("empty-space skipping changes no pixel and takes fewer samples", "[render][block_renderer]") {
    // A small opaque ball in a big empty block.
    VolumeDesc desc{{65, 65, 65}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = allocate_block(layout.extent(0), desc.type);
    auto* v = reinterpret_cast<std::uint8_t*>(block.storage->data());
    for (int k = 0; k < 65; ++k)
        for (int j = 0; j < 65; ++j)
            for (int i = 0; i < 65; ++i) {
                double r = std::sqrt((i - 40.0) * (i - 40) + (j - 30.0) * (j - 30) + (k - 32.0) * (k - 32));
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
        PartialImage a = march_block(block, nullptr, view, {0, 0, 80, 60}, lut, {0.5, 1.0f}, plain);
        PartialImage b = march_block(block, &accel, view, {0, 0, 80, 60}, lut, {0.5, 1.0f}, skipped);
        INFO("eye " << eye.x << "," << eye.y << "," << eye.z);
        int bad = 0;
        for (size_t i = 0; i < a.rgba.size(); i += 4) if (a.rgba[i+3] != b.rgba[i+3]) { if (bad++ < 3) UNSCOPED_INFO("pixel " << (i/4)%80 << "," << (i/4)/80 << " " << a.rgba[i+3] << " vs " << b.rgba[i+3]); }
        REQUIRE(bad == 0);
        CHECK(skipped.samples < plain.samples);
        if (eye.x > 100) CHECK(skipped.samples < plain.samples / 2);
    }
}
