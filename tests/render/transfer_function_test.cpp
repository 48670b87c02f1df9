#include "render/transfer_function.h"
#include "render/detail/half.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <cmath>

using namespace tessera;
using namespace tessera::render;

namespace {
TransferFunction ramp() {
    TransferFunction tf;
    tf.color = {{0, 0, 0, 0}, {100, 1, 0.5, 0.25}};
    tf.opacity = {{0, 0}, {50, 0}, {100, 0.8}};
    tf.unit_distance = 2.0;
    return tf;
}
}  // namespace

TEST_CASE("colour and opacity interpolate linearly and clamp outside the points",
          "[render][transfer_function]") {
    TransferFunction tf = ramp();
    CHECK(tf.opacity_at(75) == Approx(0.4));
    CHECK(tf.opacity_at(-10) == 0);
    CHECK(tf.opacity_at(500) == Approx(0.8));
    CHECK(tf.color_at(50).x == Approx(0.5));
    CHECK(tf.max_opacity(0, 50) == 0);
    CHECK(tf.max_opacity(0, 60) == Approx(0.16));
    CHECK(tf.max_opacity(80, 200) == Approx(0.8));
}

TEST_CASE("the lookup table corrects opacity for the step and premultiplies colour",
          "[render][transfer_function]") {
    TransferFunction tf = ramp();
    const double step = 0.5;
    TransferLut lut(tf, step);
    const auto& e = lut.entry(TransferLut::kLutSize - 1);
    const double a = 1 - std::pow(1 - 0.8, step / tf.unit_distance);
    // Entries are rounded to half precision: within half an ulp of 11 significant bits.
    const double half_ulp = std::ldexp(1.0, -11);
    CHECK(e[3] == Approx(a).epsilon(half_ulp));
    CHECK(e[0] == Approx(1.0 * a).epsilon(half_ulp));
    CHECK(e[1] == Approx(0.5 * a).epsilon(half_ulp));
    CHECK(e[3] != Approx(a).epsilon(1e-6));  // rounded: 1 - 0.2^0.25 is no half
    // The packed halves widen to exactly the float entries.
    for (int i : {0, 1000, TransferLut::kLutSize - 1}) {
        const std::uint64_t packed = lut.packed()[i];
        for (int c = 0; c < 4; ++c) {
            CHECK(detail::float_from_half(static_cast<std::uint16_t>(packed >> (16 * c))) ==
                  lut.entry(i)[c]);
        }
    }
    CHECK(lut.is_transparent(0, 49));
    CHECK_FALSE(lut.is_transparent(0, 52));
}

TEST_CASE("an opacity outside [0, 1] is rejected naming the point and value",
          "[render][transfer_function]") {
    TransferFunction tf = ramp();
    tf.opacity[2].alpha = 1.4;
    try {
        validate(tf, "brain.toml");
        FAIL("no exception");
    } catch (const InputError& e) {
        CHECK_THAT(e.what(), Catch::Contains("opacity[2]") && Catch::Contains("1.4") &&
                                 Catch::Contains("[0, 1]"));
    }
}

TEST_CASE("decreasing scalar values and a bad unit distance are rejected",
          "[render][transfer_function]") {
    TransferFunction tf = ramp();
    tf.opacity[1].x = -5;
    CHECK_THROWS_AS(validate(tf, "x"), InputError);
    tf = ramp();
    tf.unit_distance = 0;
    CHECK_THROWS_WITH(validate(tf, "x"), Catch::Contains("unit_distance = 0"));
}
