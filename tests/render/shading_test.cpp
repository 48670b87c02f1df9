#include "render/shading.h"
#include "render/block_renderer.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <vector>

using namespace tessera::render;

namespace {

TransferFunction flat_tf(double alpha) {
    TransferFunction tf;
    tf.color = {{0, 0.2, 0.6, 1.0}, {255, 0.2, 0.6, 1.0}};
    tf.opacity = {{0, alpha}, {255, alpha}};
    tf.unit_distance = 1.0;
    return tf;
}

// Fills every stored voxel of `block` with value(global i, j, k).
template <typename T, typename F>
void fill(BlockData& block, F value) {
    const BlockExtent& e = block.extent;
    const Index3 d = e.voxel_dims();
    auto* v = reinterpret_cast<T*>(block.storage->data());
    for (std::int64_t k = 0; k < d[2]; ++k)
        for (std::int64_t j = 0; j < d[1]; ++j)
            for (std::int64_t i = 0; i < d[0]; ++i)
                v[i + d[0] * (j + d[1] * k)] =
                    static_cast<T>(value(e.voxel_lo[0] + i, e.voxel_lo[1] + j, e.voxel_lo[2] + k));
    compute_value_ranges(block);
}

MarchParams shaded(const ShadingModel& model, const CameraView& view, double step, bool simd,
                   int width = 16) {
    MarchParams p{step, 2.0f, simd, width};
    p.shading = make_shading(model, view.forward());
    return p;
}

ShadingModel on() {
    ShadingModel m;
    m.enabled = true;
    return m;
}

}  // namespace

TEST_CASE("a linear ramp, whose gradient is constant, gives the closed-form shaded colour",
          "[render][shading]") {
    // f = 5 i along x; the camera looks down -x, so with the normal flipped to face the viewer
    // n = +x everywhere (also at the volume's faces, where the clamped differences halve |g|).
    VolumeDesc desc{{41, 21, 21}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = allocate_block(layout.extent(0), desc.type);
    fill<std::uint8_t>(block, [](auto i, auto, auto) { return 5 * i; });
    TransferLut lut(flat_tf(0.05), 0.5);
    CameraView view({{80, 10, 10}, {0, 10, 10}, {0, 0, 1}, 10.0}, 16, 12);
    const Rect all{0, 0, 16, 12};
    MarchStats st;
    struct Light {
        const char* name;
        std::optional<Vec3> direction;
        double n_dot_l, n_dot_h;
    };
    // to_light l and half vector h = normalize(l - v) with v = -x.
    const double c60 = std::cos(kPi / 3), s60 = std::sin(kPi / 3);
    const Vec3 h60 = normalize(Vec3{c60 + 1, 0, s60});
    const Light lights[] = {
        {"headlight", std::nullopt, 1.0, 1.0},
        {"light from above", Vec3{0, 0, -1}, 0.0, 0.0},
        {"light at 60 degrees", Vec3{-c60, 0, -s60}, c60, h60.x},
    };
    for (const Light& light : lights) {
        for (int kernel = 0; kernel < 3; ++kernel) {
            const PartialImage plain = march_block(
                block, nullptr, view, all, lut, {0.5, 2.0f, kernel > 0, kernel == 1 ? 8 : 16}, st);
            ShadingModel m = on();
            m.light_direction = light.direction;
            const MarchParams p = shaded(m, view, 0.5, kernel > 0, kernel == 1 ? 8 : 16);
            const PartialImage image = march_block(block, nullptr, view, all, lut, p, st);
            const double fd = m.ambient + m.diffuse * light.n_dot_l;
            const double spec =
                light.n_dot_l > 0 ? m.specular * std::pow(light.n_dot_h, m.specular_power) : 0;
            CAPTURE(light.name, kernel);
            for (size_t i = 0; i < image.rgba.size(); i += 4) {
                const float alpha = plain.rgba[i + 3];
                REQUIRE(alpha > 0.5f);
                REQUIRE(image.rgba[i + 3] == alpha);  // shading never changes opacity
                for (int c = 0; c < 3; ++c) {
                    // Every sample has the same colour c and opacity a, so the pixel is
                    // (c fd + a spec) / a times its alpha (the table's specular by 1e-3).
                    const double expected = fd * plain.rgba[i + size_t(c)] + spec * alpha;
                    REQUIRE(image.rgba[i + size_t(c)] == Approx(expected).margin(2e-3));
                }
            }
        }
    }
}

TEST_CASE("a sample without a gradient keeps its unshaded colour", "[render][shading]") {
    VolumeDesc desc{{30, 30, 30}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {100, 100, 100});
    BlockData block = allocate_block(layout.extent(0), desc.type);
    fill<std::uint8_t>(block, [](auto, auto, auto) { return 120; });
    TransferLut lut(flat_tf(0.05), 0.5);
    CameraView view({{70, -20, 40}, {15, 15, 15}, {0, 0, 1}, 30.0}, 24, 20);
    for (int kernel = 0; kernel < 3; ++kernel) {
        MarchStats a, b;
        const PartialImage plain = march_block(block, nullptr, view, {0, 0, 24, 20}, lut,
                                               {0.5, 2.0f, kernel > 0, kernel == 1 ? 8 : 16}, a);
        const PartialImage lit =
            march_block(block, nullptr, view, {0, 0, 24, 20}, lut,
                        shaded(on(), view, 0.5, kernel > 0, kernel == 1 ? 8 : 16), b);
        CAPTURE(kernel);
        REQUIRE(plain.rgba == lit.rgba);
    }
}

TEST_CASE("the SIMD kernels shade as the scalar kernel does, to float rounding",
          "[render][shading]") {
    auto type = GENERATE(ScalarType::UInt8, ScalarType::UInt16, ScalarType::Float32);
    VolumeDesc desc{{45, 38, 51}, {1.0, 0.8, 1.2}, type};
    BlockLayout layout(desc, {20, 17, 30});
    const double top = type == ScalarType::UInt8 ? 255 : (type == ScalarType::UInt16 ? 65535 : 1);
    TransferFunction tf;
    tf.color = {{0, 0.1, 0.3, 0.9}, {top * 0.5, 0.9, 0.6, 0.1}, {top, 1, 0.1, 0.1}};
    tf.opacity = {{0, 0}, {top * 0.2, 0}, {top, 0.6}};
    TransferLut lut(tf, 0.4);
    ShadingModel fixed = on();
    fixed.light_direction = Vec3{0.3, 0.5, -1};
    fixed.specular_power = 23.5;
    for (const BlockExtent& e : layout.extents()) {
        BlockData block = allocate_block(e, type);
        auto value = [&](auto i, auto j, auto k) {
            const double v = 0.5 + 0.5 * std::sin(double(i) * 0.31) *
                                       std::cos(double(j) * 0.23 + double(k) * 0.17);
            return v * top;
        };
        if (type == ScalarType::UInt8) fill<std::uint8_t>(block, value);
        if (type == ScalarType::UInt16) fill<std::uint16_t>(block, value);
        if (type == ScalarType::Float32) fill<float>(block, value);
        for (const ShadingModel& model : {on(), fixed}) {
            for (int width : {8, 16}) {
                CameraView view({{70, -30, 40}, {22, 15, 30}, {0, 0, 1}, 45}, 48, 40);
                MarchStats a, b;
                const PartialImage scalar = march_block(block, nullptr, view, {0, 0, 48, 40}, lut,
                                                        shaded(model, view, 0.4, false), a);
                const PartialImage simd = march_block(block, nullptr, view, {0, 0, 48, 40}, lut,
                                                      shaded(model, view, 0.4, true, width), b);
                CAPTURE(e.id, width, model.light_direction.has_value());
                for (size_t i = 0; i < scalar.rgba.size(); ++i) {
                    CAPTURE(i);
                    REQUIRE(std::abs(scalar.rgba[i] - simd.rgba[i]) <= 2e-5f);
                }
                CHECK(a.samples == b.samples);
            }
        }
    }
}

TEST_CASE("shading coefficients out of range are rejected, naming the key and value",
          "[render][shading]") {
    ShadingModel m = on();
    m.diffuse = 1.5;
    CHECK_THROWS_MATCHES(validate(m, "shading"), tessera::InputError,
                         Catch::Message("shading.diffuse = 1.5; expected a value in [0, 1]"));
    m = on();
    m.specular_power = -1;
    CHECK_THROWS_MATCHES(
        validate(m, "shading"), tessera::InputError,
        Catch::Message("shading.specular_power = -1; expected a value in [0, 1000]"));
    m = on();
    m.light_direction = Vec3{0, 0, 0};
    CHECK_THROWS_WITH(validate(m, "shading"),
                      Catch::Contains("shading.light_direction = (0, 0, 0); expected a finite"));
}

TEST_CASE("shading does not depend on the scale of the data, in every kernel",
          "[render][shading]") {
    // The same ramp as float32 values scaled by 1e-30 .. 1e30, with the transfer function's
    // points scaled alike: the same picture (no underflow of |g|^2 to "no gradient", no
    // overflow to NaN).
    VolumeDesc desc{{41, 21, 21}, {1, 1, 1}, ScalarType::Float32};
    BlockLayout layout(desc, {100, 100, 100});
    CameraView view({{80, 10, 10}, {0, 10, 10}, {0, 0, 1}, 10.0}, 16, 12);
    const Rect all{0, 0, 16, 12};
    std::vector<PartialImage> reference;
    for (double scale : {1.0, 1e-30, 1e-12, 1e12, 1e30}) {
        BlockData block = allocate_block(layout.extent(0), desc.type);
        fill<float>(block, [&](auto i, auto, auto) { return double(5 * i) * scale; });
        TransferFunction tf = flat_tf(0.05);
        for (auto& p : tf.color) p.x *= scale;
        for (auto& p : tf.opacity) p.x *= scale;
        TransferLut lut(tf, 0.5);
        ShadingModel m = on();
        m.light_direction = Vec3{-0.5, 0, -0.8};
        for (int kernel = 0; kernel < 3; ++kernel) {
            MarchStats st;
            const PartialImage image =
                march_block(block, nullptr, view, all, lut,
                            shaded(m, view, 0.5, kernel > 0, kernel == 1 ? 8 : 16), st);
            CAPTURE(scale, kernel);
            if (reference.size() < 3) {
                reference.push_back(image);
                continue;
            }
            for (size_t i = 0; i < image.rgba.size(); ++i) {
                REQUIRE(std::isfinite(image.rgba[i]));
                REQUIRE(image.rgba[i] == Approx(reference[size_t(kernel)].rgba[i]).margin(1e-5));
            }
        }
    }
}
