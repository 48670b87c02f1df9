#pragma once
// Small fixed-size vector types for geometry. Doubles for anything that decides which block a
// sample belongs to (ray/box intervals), floats in the per-sample inner loops.

#include <fmt/format.h>

#include <array>
#include <cmath>
#include <cstdint>

namespace tessera::render {

constexpr double kPi = 3.14159265358979323846;

struct Vec3 {
    double x = 0, y = 0, z = 0;
    double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
    double& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(Vec3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
inline Vec3 operator*(double s, Vec3 a) { return a * s; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double length(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(Vec3 a) { return a * (1.0 / length(a)); }

// Integer index triple (voxels, cells, blocks). 64-bit: 6502^3 voxels overflow 32 bits.
using Index3 = std::array<std::int64_t, 3>;

// Axis-aligned box in world space, half-open [lo, hi) on every axis.
struct Box3 {
    Vec3 lo, hi;
};

// A pixel rectangle [x0, x1) x [y0, y1). Empty when x0 >= x1 or y0 >= y1.
struct Rect {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    int width() const { return x1 > x0 ? x1 - x0 : 0; }
    int height() const { return y1 > y0 ? y1 - y0 : 0; }
    bool empty() const { return x1 <= x0 || y1 <= y0; }
    std::int64_t area() const { return std::int64_t(width()) * height(); }
    bool operator==(const Rect& o) const {
        return x0 == o.x0 && y0 == o.y0 && x1 == o.x1 && y1 == o.y1;
    }
};

inline Rect intersect(Rect a, Rect b) {
    Rect r{std::max(a.x0, b.x0), std::max(a.y0, b.y0), std::min(a.x1, b.x1), std::min(a.y1, b.y1)};
    if (r.empty()) return Rect{};
    return r;
}

// Bounding rectangle of both (an empty rect is the identity).
inline Rect unite(Rect a, Rect b) {
    if (a.empty()) return b;
    if (b.empty()) return a;
    return {std::min(a.x0, b.x0), std::min(a.y0, b.y0), std::max(a.x1, b.x1), std::max(a.y1, b.y1)};
}

// True if `inner` lies within `outer` (an empty inner lies within anything).
inline bool contains(Rect outer, Rect inner) {
    return inner.empty() || (inner.x0 >= outer.x0 && inner.y0 >= outer.y0 && inner.x1 <= outer.x1 &&
                             inner.y1 <= outer.y1);
}

}  // namespace tessera::render

template <>
struct fmt::formatter<tessera::render::Vec3> : fmt::formatter<double> {
    template <typename Ctx>
    auto format(const tessera::render::Vec3& v, Ctx& ctx) const {
        return fmt::format_to(ctx.out(), "({}, {}, {})", v.x, v.y, v.z);
    }
};

template <>
struct fmt::formatter<tessera::render::Rect> : fmt::formatter<int> {
    template <typename Ctx>
    auto format(const tessera::render::Rect& r, Ctx& ctx) const {
        return fmt::format_to(ctx.out(), "[{},{})x[{},{})", r.x0, r.x1, r.y0, r.y1);
    }
};
