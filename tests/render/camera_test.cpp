#include "render/camera.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <random>

using namespace tessera;
using namespace tessera::render;

TEST_CASE("the centre ray points at look_at", "[render][camera]") {
    Camera cam{{10, 0, 0}, {0, 0, 0}, {0, 0, 1}, 30};
    CameraView view(cam, 101, 51);
    Vec3 d = view.ray_direction(50, 25);
    CHECK(d.x == Approx(-1));
    CHECK(std::abs(d.y) < 1e-12);
    CHECK(std::abs(d.z) < 1e-12);
    // Top row looks up, left column looks to the camera's left (+y seen from +x looking at -x).
    CHECK(view.ray_direction(50, 0).z > 0);
    CHECK(view.ray_direction(0, 25).y < 0);
}

TEST_CASE("a footprint contains the pixel of every point of the box", "[render][camera]") {
    Camera cam{{3, -4, 2.5}, {0.5, 0.5, 0.5}, {0, 0, 1}, 40};
    CameraView view(cam, 200, 150);
    Box3 box{{0, 0, 0}, {1, 1, 1}};
    Rect f = view.footprint(box);
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> u(0, 1);
    int hits = 0;
    for (int py = 0; py < 150; ++py) {
        for (int px = 0; px < 200; ++px) {
            Vec3 d = view.ray_direction(px, py);
            // Does the ray hit the box? (slab test)
            double t0 = 0, t1 = 1e9;
            for (int a = 0; a < 3; ++a) {
                double ta = (box.lo[a] - cam.position[a]) / d[a],
                       tb = (box.hi[a] - cam.position[a]) / d[a];
                t0 = std::max(t0, std::min(ta, tb));
                t1 = std::min(t1, std::max(ta, tb));
            }
            if (t0 < t1) {
                ++hits;
                CAPTURE(px, py, f);
                REQUIRE((px >= f.x0 && px < f.x1 && py >= f.y0 && py < f.y1));
            }
        }
    }
    CHECK(hits > 100);
}

TEST_CASE("a field of view outside (0, 180) is rejected naming the key and value",
          "[render][camera]") {
    auto fov = GENERATE(0.0, -5.0, 180.0, 200.0);
    Camera cam{{3, 0, 0}, {0, 0, 0}, {0, 0, 1}, fov};
    try {
        validate(cam, "camera");
        FAIL("no exception");
    } catch (const InputError& e) {
        CHECK_THAT(e.what(), Catch::Contains("camera.fov_deg") && Catch::Contains("(0, 180)"));
    }
}

TEST_CASE("an orbit returns to its start after a full turn and keeps the distance",
          "[render][camera]") {
    Camera cam{{10, 0, 3}, {1, 1, 1}, {0, 0, 1}, 30};
    Orbit orbit{8, std::nullopt, {0, 0, 1}};
    Camera last = orbit_camera(cam, orbit, 8);
    CHECK(last.position.x == Approx(cam.position.x));
    CHECK(last.position.y == Approx(cam.position.y).margin(1e-9));
    for (int f = 0; f < 8; ++f) {
        CHECK(length(orbit_camera(cam, orbit, f).position - cam.look_at) ==
              Approx(length(cam.position - cam.look_at)));
    }
    orbit.elevation_deg = 30;
    Camera raised = orbit_camera(cam, orbit, 0);
    Vec3 off = raised.position - cam.look_at;
    CHECK(off.z / length(off) == Approx(0.5));
}
