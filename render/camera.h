#pragma once
// A perspective pinhole camera and its per-image view: ray directions through pixel centres and
// the projection of boxes to pixel footprints. Pixel (0, 0) is the top-left; rows go down.

#include "render/math.h"

#include <optional>
#include <string>

namespace tessera::render {

struct Camera {
    Vec3 position{0, 0, 1};
    Vec3 look_at{0, 0, 0};
    Vec3 up{0, 0, 1};
    double fov_deg = 30.0;  // vertical field of view, in (0, 180)
};

// The default view of a volume whose world bounds are [0, extent): looking at their centre from
// azimuth 0 (+x), elevation 20 degrees, up +z, at the distance where the bounding sphere fills
// the vertical field of view: how the CLI and the in-situ API frame a volume by default, and
// the view of the VTK comparison (docs/performance.md).
Camera framing_camera(Vec3 extent, double fov_deg);

// Throws InputError naming `source` for a fov outside (0, 180), position == look_at, a zero up
// vector or up parallel to the view direction, or non-finite values.
void validate(const Camera& camera, const std::string& source);

// A turntable around `axis` (through the camera's look_at): frame f of `frames` rotates the base
// position by 360 deg * f / frames. If elevation_deg is set, the base position is first moved to
// that elevation above the plane normal to the axis, keeping its distance and azimuth.
struct Orbit {
    int frames = 1;
    std::optional<double> elevation_deg;
    Vec3 axis{0, 0, 1};
};

// Throws InputError for frames < 1, a zero axis, elevation outside (-90, 90).
void validate(const Orbit& orbit, const std::string& source);

// The camera of frame `frame` of the orbit.
Camera orbit_camera(const Camera& base, const Orbit& orbit, int frame);

// Throws InputError naming `source`, the frame and the bad vector if the camera of any frame of
// `orbit` around `base` is not a valid camera (validate above): with elevation_deg, an orbit can
// tilt the view onto `up`, which would give a NaN camera basis and a black frame.
void validate_orbit_cameras(const Camera& base, const Orbit& orbit, const std::string& source);

class CameraView {
  public:
    CameraView(const Camera& camera, int width, int height);

    Vec3 eye() const { return eye_; }
    // Unit view direction (eye towards look_at).
    Vec3 forward() const { return forward_; }
    int width() const { return width_; }
    int height() const { return height_; }
    // Unit direction of the ray through the centre of pixel (px, py). A pure function of the
    // camera and the pixel, so every block and rank computes the same ray.
    Vec3 ray_direction(int px, int py) const {
        double sx = (2.0 * (px + 0.5) / width_ - 1.0) * half_width_;
        double sy = (1.0 - 2.0 * (py + 0.5) / height_) * half_height_;
        return normalize(forward_ + right_ * sx + up_ * sy);
    }
    // Conservative pixel rectangle of the rays that can hit `box` (clipped to the image); the
    // whole image if part of the box lies behind the eye.
    Rect footprint(const Box3& box) const;

  private:
    Vec3 eye_, forward_, right_, up_;
    double half_width_ = 0, half_height_ = 0;
    int width_ = 0, height_ = 0;
};

}  // namespace tessera::render
