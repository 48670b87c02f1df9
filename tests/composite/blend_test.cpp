#include "composite/blend.h"

#include <catch2/catch.hpp>

#include <cstring>
#include <random>

using namespace tessera;
using namespace tessera::composite;
using render::PartialImage;
using render::Rect;

TEST_CASE("blending under shows the back image through the front's transparency",
          "[composite][blend]") {
    PartialImage front({0, 0, 2, 1});
    front.rgba = {0.5f, 0, 0, 0.5f, 0, 0, 0, 0};
    PartialImage back({0, 0, 2, 1});
    back.rgba = {0, 0.8f, 0, 0.8f, 0, 0, 1, 1};
    blend_under(front, back);
    CHECK(front.rgba[0] == Approx(0.5));
    CHECK(front.rgba[1] == Approx(0.4));
    CHECK(front.rgba[3] == Approx(0.9));
    CHECK(front.rgba[6] == Approx(1));
    CHECK(front.rgba[7] == Approx(1));
}

TEST_CASE("blending grows the front image to the union of both rectangles", "[composite][blend]") {
    PartialImage front({2, 2, 4, 4});
    for (float& v : front.rgba) v = 0.25f;
    PartialImage back({3, 1, 6, 3});
    for (float& v : back.rgba) v = 0.5f;
    blend_under(front, back);
    CHECK(front.rect == render::Rect{2, 1, 6, 4});
    CHECK(front.row(1)[0] == 0.0f);  // (2,1): neither
    CHECK(front.row(1)[(3 - 2) * 4] == 0.5f);  // (3,1): back only
    CHECK(front.row(2)[0] == 0.25f);  // (2,2): front only
    CHECK(front.row(2)[(3 - 2) * 4] == Approx(0.25f + 0.75f * 0.5f));  // both
    CHECK(front.row(3)[(5 - 2) * 4] == 0.0f);
}

TEST_CASE("the background shows through in proportion to transparency, rounded to nearest",
          "[composite][blend]") {
    float rgba[8] = {0, 0, 0, 0, 0.5f, 0.25f, 0, 0.5f};
    std::uint8_t rgb[6];
    over_background_rgb8(rgba, 2, {1.0f, 0.0f, 0.2f}, rgb);
    CHECK(rgb[0] == 255);
    CHECK(rgb[2] == 51);
    CHECK(rgb[3] == 255);  // 0.5 + 0.5*1
    CHECK(rgb[4] == 64);  // 0.25 -> 63.75
    CHECK(rgb[5] == 26);  // 0.1 -> 25.5
}

TEST_CASE("the SIMD blend kernel gives exactly the scalar kernel's pixels", "[composite][blend]") {
    auto count = GENERATE(0, 1, 2, 3, 17, 1000);
    std::vector<float> front(static_cast<size_t>(count) * 4), back(front.size());
    for (size_t i = 0; i < front.size(); ++i) {
        front[i] = float((i * 37) % 101) / 101.0f * ((i % 4 == 3) ? 1.0f : 0.5f);
        back[i] = float((i * 53) % 97) / 97.0f * 0.5f;
    }
    std::vector<float> expected = front;
    blend_under_span_scalar(expected.data(), back.data(), count);
    blend_under_span(front.data(), back.data(), count);
    REQUIRE(front == expected);
}

TEST_CASE("cropping to the content keeps every non-zero pixel and blends bit-identically",
          "[composite][blend]") {
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    std::uniform_int_distribution<int> pos(0, 40);
    for (int trial = 0; trial < 200; ++trial) {
        // A 48x40 image at an offset, zero except for a random sparse blob (sometimes nothing,
        // sometimes a pixel whose only non-zero channel is a colour).
        const Rect r{16, 8, 64, 48};
        PartialImage image(r);
        const int blobs = trial % 10 == 0 ? 0 : 1 + trial % 4;
        for (int b = 0; b < blobs; ++b) {
            const int x = r.x0 + pos(rng), y = r.y0 + pos(rng) % r.height();
            float* p = image.row(y) + (x - r.x0) * 4;
            const float a = u(rng);
            p[0] = a * u(rng), p[1] = b == 1 ? 0.0f : a * u(rng), p[2] = a * u(rng),
            p[3] = b == 2 ? 0.0f : a;
        }
        const PartialImage original = image;
        PartialImage cropped = crop_to_content(std::move(image));
        CAPTURE(trial, cropped.rect.x0, cropped.rect.y0, cropped.rect.x1, cropped.rect.y1);
        REQUIRE(render::contains(r, cropped.rect));
        REQUIRE(cropped.rect.empty() == (blobs == 0));
        // Every non-zero pixel is inside, with its value; the crop's border rows and columns
        // each hold one (the rect is the bounding box, not just a cover).
        bool top = false, bottom = false, left = false, right = false;
        for (int y = r.y0; y < r.y1; ++y) {
            for (int x = r.x0; x < r.x1; ++x) {
                const float* p = original.row(y) + (x - r.x0) * 4;
                const bool content = p[0] != 0 || p[1] != 0 || p[2] != 0 || p[3] != 0;
                if (!content) continue;
                REQUIRE(render::contains(cropped.rect, Rect{x, y, x + 1, y + 1}));
                REQUIRE(std::memcmp(cropped.row(y) + (x - cropped.rect.x0) * 4, p,
                                    4 * sizeof(float)) == 0);
                top |= y == cropped.rect.y0, bottom |= y == cropped.rect.y1 - 1;
                left |= x == cropped.rect.x0, right |= x == cropped.rect.x1 - 1;
            }
        }
        if (blobs > 0) REQUIRE((top && bottom && left && right));
        // Under a front image and with a back image under it: the same bits as the uncropped one.
        PartialImage front(Rect{0, 0, 70, 50}), front_cropped;
        for (float& v : front.rgba) v = u(rng) < 0.5f ? 0.0f : 0.5f * u(rng);
        front_cropped = front;
        blend_under(front, original);
        blend_under(front_cropped, cropped);
        REQUIRE(front.rect == front_cropped.rect);
        REQUIRE(std::memcmp(front.rgba.data(), front_cropped.rgba.data(),
                            front.rgba.size() * sizeof(float)) == 0);
        PartialImage over = original, over_cropped = cropped;
        PartialImage back(Rect{10, 4, 60, 44});
        for (float& v : back.rgba) v = u(rng);
        blend_under(over, back);
        blend_under(over_cropped, back);
        PartialImage a(Rect{0, 0, 70, 50}), b(Rect{0, 0, 70, 50});
        blend_under(a, over);
        blend_under(b, over_cropped);
        REQUIRE(std::memcmp(a.rgba.data(), b.rgba.data(), a.rgba.size() * sizeof(float)) == 0);
    }
}
