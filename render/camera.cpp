#include "render/camera.h"

#include "runtime/input_error.h"

#include <algorithm>
#include <cmath>

namespace tessera::render {
namespace {

bool finite(Vec3 v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

// Rotates v about the unit axis by `radians` (Rodrigues).
Vec3 rotate(Vec3 v, Vec3 axis, double radians) {
    double c = std::cos(radians), s = std::sin(radians);
    return v * c + cross(axis, v) * s + axis * (dot(axis, v) * (1 - c));
}
}  // namespace

void validate(const Camera& camera, const std::string& source) {
    if (!(camera.fov_deg > 0 && camera.fov_deg < 180)) {
        throw InputError(
            fmt::format("{}.fov_deg = {}; expected a value in (0, 180)", source, camera.fov_deg));
    }
    if (!finite(camera.position) || !finite(camera.look_at) || !finite(camera.up)) {
        throw InputError(fmt::format("{}: position {}, look_at {}, up {}; expected finite values",
                                     source, camera.position, camera.look_at, camera.up));
    }
    Vec3 view = camera.look_at - camera.position;
    if (length(view) == 0) {
        throw InputError(fmt::format("{}.position = {} equals look_at; expected distinct points",
                                     source, camera.position));
    }
    if (length(camera.up) == 0 || length(cross(normalize(view), normalize(camera.up))) < 1e-9) {
        throw InputError(
            fmt::format("{}.up = {} is zero or parallel to the view direction {}; expected a "
                        "vector that is not",
                        source, camera.up, view));
    }
}

void validate(const Orbit& orbit, const std::string& source) {
    if (orbit.frames < 1) {
        throw InputError(
            fmt::format("{}.frames = {}; expected an integer >= 1", source, orbit.frames));
    }
    if (!finite(orbit.axis) || length(orbit.axis) == 0) {
        throw InputError(
            fmt::format("{}.axis = {}; expected a non-zero vector", source, orbit.axis));
    }
    if (orbit.elevation_deg && !(*orbit.elevation_deg > -90 && *orbit.elevation_deg < 90)) {
        throw InputError(fmt::format("{}.elevation_deg = {}; expected a value in (-90, 90)", source,
                                     *orbit.elevation_deg));
    }
}

Camera orbit_camera(const Camera& base, const Orbit& orbit, int frame) {
    Camera camera = base;
    Vec3 axis = normalize(orbit.axis);
    Vec3 offset = base.position - base.look_at;
    if (orbit.elevation_deg) {
        double distance = length(offset);
        Vec3 planar = offset - axis * dot(offset, axis);
        if (length(planar) < 1e-12 * distance) {
            // Looking along the axis: any azimuth will do; pick one perpendicular to it.
            planar =
                std::abs(axis.x) < 0.9 ? cross(axis, Vec3{1, 0, 0}) : cross(axis, Vec3{0, 1, 0});
        }
        double e = *orbit.elevation_deg * kPi / 180;
        offset = (normalize(planar) * std::cos(e) + axis * std::sin(e)) * distance;
    }
    double angle = 2 * kPi * frame / orbit.frames;
    camera.position = base.look_at + rotate(offset, axis, angle);
    camera.up = rotate(base.up, axis, angle);
    return camera;
}

void validate_orbit_cameras(const Camera& base, const Orbit& orbit, const std::string& source) {
    for (int f = 0; f < orbit.frames; ++f) {
        validate(orbit_camera(base, orbit, f),
                 fmt::format("{} (axis {}{}), frame {} of {}: camera", source, orbit.axis,
                             orbit.elevation_deg
                                 ? fmt::format(", elevation_deg {}", *orbit.elevation_deg)
                                 : std::string(),
                             f, orbit.frames));
    }
}

CameraView::CameraView(const Camera& camera, int width, int height)
    : eye_(camera.position), width_(width), height_(height) {
    forward_ = normalize(camera.look_at - camera.position);
    right_ = normalize(cross(forward_, camera.up));
    up_ = cross(right_, forward_);
    half_height_ = std::tan(camera.fov_deg * kPi / 360.0);
    half_width_ = half_height_ * width / height;
}

Rect CameraView::footprint(const Box3& box) const {
    const Rect image{0, 0, width_, height_};
    double x_min = 1e300, x_max = -1e300, y_min = 1e300, y_max = -1e300;
    for (int corner = 0; corner < 8; ++corner) {
        Vec3 p{(corner & 1) ? box.hi.x : box.lo.x, (corner & 2) ? box.hi.y : box.lo.y,
               (corner & 4) ? box.hi.z : box.lo.z};
        Vec3 d = p - eye_;
        double depth = dot(d, forward_);
        if (depth <= 1e-9 * (1 + length(d))) return image;
        // Screen coordinates in pixels (continuous; pixel px spans [px, px+1)).
        double x = (dot(d, right_) / depth / half_width_ + 1.0) * 0.5 * width_;
        double y = (1.0 - dot(d, up_) / depth / half_height_) * 0.5 * height_;
        x_min = std::min(x_min, x);
        x_max = std::max(x_max, x);
        y_min = std::min(y_min, y);
        y_max = std::max(y_max, y);
    }
    // Pixel centres px + 0.5 within [x_min, x_max], widened by one pixel for rounding.
    auto lo = [](double v) { return static_cast<int>(std::max(std::floor(v - 0.5) - 1, -1e9)); };
    auto hi = [](double v) { return static_cast<int>(std::min(std::ceil(v - 0.5) + 2, 1e9)); };
    return intersect(image, Rect{lo(x_min), lo(y_min), hi(x_max), hi(y_max)});
}

Camera framing_camera(Vec3 extent, double fov_deg) {
    const Vec3 centre = extent * 0.5;
    const double radius = length(extent) * 0.5;
    const double distance = radius / std::sin(fov_deg * kPi / 360.0);
    const double elevation = 20 * kPi / 180;
    return {centre + Vec3{std::cos(elevation), 0, std::sin(elevation)} * distance,
            centre,
            {0, 0, 1},
            fov_deg};
}

}  // namespace tessera::render
