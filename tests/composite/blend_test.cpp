#include "composite/blend.h"

#include <catch2/catch.hpp>

using namespace tessera;
using namespace tessera::composite;
using render::PartialImage;

TEST_CASE("blending under shows the back image through the front's transparency", "[composite][blend]") {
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
    CHECK(front.row(1)[0] == 0.0f);                        // (2,1): neither
    CHECK(front.row(1)[(3 - 2) * 4] == 0.5f);               // (3,1): back only
    CHECK(front.row(2)[0] == 0.25f);                        // (2,2): front only
    CHECK(front.row(2)[(3 - 2) * 4] == Approx(0.25f + 0.75f * 0.5f));  // both
    CHECK(front.row(3)[(5 - 2) * 4] == 0.0f);
}

TEST_CASE("the background shows through in proportion to transparency, rounded to nearest", "[composite][blend]") {
    float rgba[8] = {0, 0, 0, 0, 0.5f, 0.25f, 0, 0.5f};
    std::uint8_t rgb[6];
    over_background_rgb8(rgba, 2, {1.0f, 0.0f, 0.2f}, rgb);
    CHECK(rgb[0] == 255);
    CHECK(rgb[2] == 51);
    CHECK(rgb[3] == 255);  // 0.5 + 0.5*1
    CHECK(rgb[4] == 64);   // 0.25 -> 63.75
    CHECK(rgb[5] == 26);   // 0.1 -> 25.5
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
