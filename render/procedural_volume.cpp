#include "render/procedural_volume.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace tessera::render {
namespace {

std::uint32_t hash3(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
    std::uint32_t h = seed ^ 0x9E3779B9u;
    h ^= static_cast<std::uint32_t>(x) * 0x85EBCA6Bu;
    h = (h << 13) | (h >> 19);
    h ^= static_cast<std::uint32_t>(y) * 0xC2B2AE35u;
    h = (h << 13) | (h >> 19);
    h ^= static_cast<std::uint32_t>(z) * 0x27D4EB2Fu;
    h ^= h >> 16;
    h *= 0x7FEB352Du;
    h ^= h >> 15;
    h *= 0x846CA68Bu;
    h ^= h >> 16;
    return h;
}

double lattice(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
    return hash3(x, y, z, seed) * (1.0 / 4294967295.0) * 2.0 - 1.0;
}

double smooth(double t) { return t * t * (3 - 2 * t); }

// Value noise in [-1, 1], smooth-step interpolated.
double value_noise(double x, double y, double z, std::uint32_t seed) {
    double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
    auto ix = static_cast<std::int32_t>(fx), iy = static_cast<std::int32_t>(fy),
         iz = static_cast<std::int32_t>(fz);
    double tx = smooth(x - fx), ty = smooth(y - fy), tz = smooth(z - fz);
    double c[2][2][2];
    for (int k = 0; k < 2; ++k)
        for (int j = 0; j < 2; ++j)
            for (int i = 0; i < 2; ++i) c[k][j][i] = lattice(ix + i, iy + j, iz + k, seed);
    auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
    double y0 = lerp(lerp(c[0][0][0], c[0][0][1], tx), lerp(c[0][1][0], c[0][1][1], tx), ty);
    double y1 = lerp(lerp(c[1][0][0], c[1][0][1], tx), lerp(c[1][1][0], c[1][1][1], tx), ty);
    return lerp(y0, y1, tz);
}

double fbm(double x, double y, double z, std::uint32_t seed) {
    double sum = 0, amplitude = 0.5;
    for (int octave = 0; octave < 4; ++octave) {
        sum += amplitude * value_noise(x, y, z, seed + 101u * static_cast<std::uint32_t>(octave));
        x *= 2.03;
        y *= 2.03;
        z *= 2.03;
        amplitude *= 0.5;
    }
    return sum;  // in about [-0.94, 0.94]
}

template <typename T>
T quantize(float value) {
    if constexpr (std::is_same_v<T, float>) {
        return value;
    } else {
        constexpr double top = static_cast<double>(std::numeric_limits<T>::max());
        return static_cast<T>(std::lround(std::clamp(static_cast<double>(value), 0.0, 1.0) * top));
    }
}

template <typename T>
void fill(BlockData& block, const VolumeDesc& desc) {
    const BlockExtent& e = block.extent;
    Index3 d = e.voxel_dims();
    T* out = reinterpret_cast<T*>(block.storage->data());
    for (std::int64_t k = 0; k < d[2]; ++k) {
        double w = static_cast<double>(e.voxel_lo[2] + k) / static_cast<double>(desc.dims[2] - 1);
        for (std::int64_t j = 0; j < d[1]; ++j) {
            double v =
                static_cast<double>(e.voxel_lo[1] + j) / static_cast<double>(desc.dims[1] - 1);
            for (std::int64_t i = 0; i < d[0]; ++i) {
                double u =
                    static_cast<double>(e.voxel_lo[0] + i) / static_cast<double>(desc.dims[0] - 1);
                out[i + d[0] * (j + d[1] * k)] = quantize<T>(ProceduralVolume::field(u, v, w));
            }
        }
    }
}

}  // namespace

ProceduralVolume::ProceduralVolume(VolumeDesc desc) : desc_(desc) {
    validate(desc_, "volume.procedural");
}

float ProceduralVolume::field(double u, double v, double w) {
    // The nozzle sits at (0.5, 0.5, 0.06); the plume's radius grows linearly with height.
    double height = w - 0.06;
    if (height < 0) return 0.0f;
    double radius = 0.035 + 0.32 * height;
    // Large-scale meander of the axis, growing with height.
    double sway = 0.12 * height;
    double cx = 0.5 + sway * value_noise(3.0 * w, 0.5, 0.5, 7u);
    double cy = 0.5 + sway * value_noise(0.5, 3.0 * w, 0.5, 11u);
    double dx = u - cx, dy = v - cy;
    double r = std::sqrt(dx * dx + dy * dy);
    // Turbulent displacement of the edge, stronger downstream.
    double turbulence = fbm(9.0 * u, 9.0 * v, 9.0 * w - 2.0 * height, 3u);
    double edge = radius * (1.0 + (0.25 + 0.6 * height) * turbulence);
    if (edge <= 0 || r >= edge) return 0.0f;
    double profile = 1.0 - (r / edge) * (r / edge);  // 1 on the axis, 0 at the edge
    double decay = std::exp(-1.2 * height);  // the jet weakens downstream
    double detail = 0.65 + 0.35 * fbm(17.0 * u, 17.0 * v, 17.0 * w, 5u);
    double value = 1.3 * std::sqrt(profile) * decay * detail;
    return static_cast<float>(std::clamp(value, 0.0, 1.0));
}

BlockData ProceduralVolume::load_block(const BlockExtent& extent) const {
    BlockData block = allocate_block(extent, desc_.type);
    switch (desc_.type) {
        case ScalarType::UInt8:
            fill<std::uint8_t>(block, desc_);
            break;
        case ScalarType::UInt16:
            fill<std::uint16_t>(block, desc_);
            break;
        case ScalarType::Float32:
            fill<float>(block, desc_);
            break;
    }
    compute_value_ranges(block);
    return block;
}

std::string ProceduralVolume::name() const {
    return fmt::format("procedural jet {}x{}x{} {}", desc_.dims[0], desc_.dims[1], desc_.dims[2],
                       to_string(desc_.type));
}

}  // namespace tessera::render
